//! Errors of the geometry crate: every one names the offending input.

use thiserror::Error;

/// Why a periodic triangulation could not be built or updated.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeometryError {
    /// The box sides must be finite and strictly positive.
    #[error("invalid periodic box {lx:?} x {ly:?}: both sides must be finite and > 0")]
    InvalidBox {
        /// Requested side along x.
        lx: f64,
        /// Requested side along y.
        ly: f64,
    },
    /// A box side is so small or so large that the exact predicates, which
    /// square coordinate differences and square them again, would
    /// underflow or overflow.
    #[error(
        "periodic box {lx:?} x {ly:?} is out of range: each side must lie between {min:e} and \
         {max:e} (the exact predicates raise coordinate differences to the fourth power)"
    )]
    BoxOutOfRange {
        /// Requested side along x.
        lx: f64,
        /// Requested side along y.
        ly: f64,
        /// The smallest side allowed ([`crate::PeriodicBox::MIN_SIDE`]).
        min: f64,
        /// The largest side allowed ([`crate::PeriodicBox::MAX_SIDE`]).
        max: f64,
    },
    /// More points than the 32-bit indices of the triangulation can number.
    #[error(
        "{got} points are too many: a periodic triangulation numbers its triangles and \
         corners in 32 bits, which allows at most {max} points"
    )]
    TooManyPoints {
        /// Points given.
        got: usize,
        /// The most allowed ([`crate::PeriodicTriangulation::MAX_POINTS`]).
        max: usize,
    },
    /// The box is so elongated that rounding its short side to the exact
    /// grid, which the long side sets, would change its length.
    #[error(
        "periodic box {lx:?} x {ly:?} is too elongated: the exact coordinate grid \
         ({grid:e}) that the long side sets would change a side by {change:.2e} of its \
         length (at most {max_change:e} allowed)"
    )]
    DegenerateBox {
        /// Requested side along x.
        lx: f64,
        /// Requested side along y.
        ly: f64,
        /// Grid spacing of exact coordinates.
        grid: f64,
        /// The larger relative change of a side that rounding would make.
        change: f64,
        /// The most allowed ([`crate::PeriodicBox::MAX_SNAP_CHANGE`]).
        max_change: f64,
    },
    /// The box's short side is far below the spacing of the points: each
    /// cell would wrap around the box, and the image band that certifies
    /// the triangulation would need vastly more images (a 0.01 x 6400 box
    /// of 64 points once ran for minutes and took half a gigabyte).
    #[error(
        "periodic box {lx:?} x {ly:?} is too narrow for {n} points: its short side is below \
         {min_fraction} of the mean point spacing sqrt(area / N) = {spacing:.4e}, so every \
         cell would wrap around the box; use sides closer to each other, or more points"
    )]
    BoxTooNarrow {
        /// Side along x.
        lx: f64,
        /// Side along y.
        ly: f64,
        /// Number of points.
        n: usize,
        /// Mean point spacing `sqrt(lx ly / n)`.
        spacing: f64,
        /// The least short side allowed, in spacings
        /// ([`crate::PeriodicTriangulation::MIN_SIDE_IN_SPACINGS`]).
        min_fraction: f64,
    },
    /// A point coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate ({x}, {y})")]
    NonFinite {
        /// Index of the point in the caller's order.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// A point lies more than [`crate::PeriodicBox::MAX_IMAGES`] box lengths
    /// from the box.
    #[error(
        "point {index} at ({x:?}, {y:?}) lies more than 2^31 box lengths from the box: \
         its periodic image count does not fit (are the positions in the box's units?)"
    )]
    FarOutside {
        /// Index of the point in the caller's order.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// Two points sit at the same place on the torus (after wrapping into the box and
    /// rounding to the exact coordinate grid).
    #[error(
        "points {first} and {second} coincide on the torus (after wrapping and rounding to \
         the {grid:e} grid): a Voronoi cell would be empty"
    )]
    CoincidentPoints {
        /// Index of one point.
        first: usize,
        /// Index of the other point.
        second: usize,
        /// Grid spacing of exact coordinates.
        grid: f64,
    },
    /// No points were given.
    #[error("a periodic tessellation needs at least 1 point, got 0")]
    Empty,
    /// The number of positions or displacements does not match the triangulation.
    #[error("expected {expected} points, got {got}")]
    LengthMismatch {
        /// Number of cells in the triangulation.
        expected: usize,
        /// Number supplied.
        got: usize,
    },
    /// A displacement is NaN, infinite, or so large that the run has clearly blown up.
    #[error(
        "displacement of point {index} is ({dx}, {dy}): not finite or larger than the box; \
         the time step is too large or the forces diverged"
    )]
    BadDisplacement {
        /// Index of the point.
        index: usize,
        /// Displacement along x.
        dx: f64,
        /// Displacement along y.
        dy: f64,
    },
    /// Internal consistency failure (a bug): reported rather than panicking.
    #[error("internal error in the periodic triangulation: {0}")]
    Internal(String),
}
