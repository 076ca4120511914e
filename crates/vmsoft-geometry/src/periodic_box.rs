//! The rectangular periodic box and the exact coordinate grid.
//!
//! Exact predicates on a torus are only consistent if a point and its periodic
//! image `p + (sx Lx, sy Ly)` are both represented exactly. We therefore keep
//! every coordinate and both box sides on one grid of spacing `h = 2^e`, with
//! `h` about `2^-46` times the longer side. Then every image shift used
//! anywhere (|s| < 64) is exact in f64, and Shewchuk's adaptive predicates give
//! the same answer through whichever image they are evaluated.

use crate::GeometryError;

/// Bits of resolution below the longer box side: `grid = 2^(ceil(log2 L) - GRID_BITS)`.
pub const GRID_BITS: i32 = 46;

/// A rectangular periodic domain `[0, lx) x [0, ly)` with its exact coordinate grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicBox {
    lx: f64,
    ly: f64,
    grid: f64,
    inv_grid: f64,
}

impl PeriodicBox {
    /// A box of sides `lx` x `ly`. Both sides are rounded to the exact grid
    /// (relative change below 2e-14); [`PeriodicBox::lx`] returns the value used.
    pub fn new(lx: f64, ly: f64) -> Result<Self, GeometryError> {
        if !(lx.is_finite() && ly.is_finite() && lx > 0.0 && ly > 0.0) {
            return Err(GeometryError::InvalidBox { lx, ly });
        }
        let in_range = |side: f64| (Self::MIN_SIDE..=Self::MAX_SIDE).contains(&side);
        if !(in_range(lx) && in_range(ly)) {
            return Err(GeometryError::BoxOutOfRange {
                lx,
                ly,
                min: Self::MIN_SIDE,
                max: Self::MAX_SIDE,
            });
        }
        let longest = lx.max(ly);
        let exponent = longest.log2().ceil() as i32 - GRID_BITS;
        let grid = 2f64.powi(exponent);
        let snapped_x = (lx / grid).round() * grid;
        let snapped_y = (ly / grid).round() * grid;
        if snapped_x < 64.0 * grid || snapped_y < 64.0 * grid {
            return Err(GeometryError::DegenerateBox { lx, ly, grid });
        }
        Ok(Self {
            lx: snapped_x,
            ly: snapped_y,
            grid,
            inv_grid: 1.0 / grid,
        })
    }

    /// The smallest box side allowed. The in-circle test forms squared
    /// lengths of squared lengths: at 1e-80 they underflow, while every
    /// side from 1e-60 to 1e60 was measured to tessellate (random points
    /// in a square; a margin below and above is kept).
    pub const MIN_SIDE: f64 = 1e-50;

    /// The largest box side allowed (see [`Self::MIN_SIDE`]: at 1e80 the
    /// in-circle terms overflow).
    pub const MAX_SIDE: f64 = 1e50;

    /// A square box of side `l`.
    pub fn square(l: f64) -> Result<Self, GeometryError> {
        Self::new(l, l)
    }

    /// Side along x (on the exact grid).
    #[inline]
    pub fn lx(&self) -> f64 {
        self.lx
    }

    /// Side along y (on the exact grid).
    #[inline]
    pub fn ly(&self) -> f64 {
        self.ly
    }

    /// Box area `lx * ly`.
    #[inline]
    pub fn area(&self) -> f64 {
        self.lx * self.ly
    }

    /// Spacing of the exact coordinate grid.
    #[inline]
    pub fn grid(&self) -> f64 {
        self.grid
    }

    /// Adding and removing 1.5 * 2^52 rounds to the nearest integer (ties
    /// to even) in two additions, where `f64::round` is a libm call:
    /// [`Self::snap`]'s fast path, for grid units below
    /// [`Self::SNAP_FAST_BELOW`] (2^51) in magnitude.
    pub(crate) const SNAP_MAGIC: f64 = 6_755_399_441_055_744.0;
    /// The magnitude, in grid units, below which [`Self::SNAP_MAGIC`] rounds
    /// exactly.
    pub(crate) const SNAP_FAST_BELOW: f64 = 2_251_799_813_685_248.0;

    /// `1 / grid`, exact (the grid is a power of two): [`Self::snap`]'s
    /// scale, for kernels that snap several coordinates at once.
    pub(crate) fn inverse_grid(&self) -> f64 {
        self.inv_grid
    }

    /// Round a coordinate to the nearest grid point (exact: `grid` is a power of two).
    #[inline]
    pub fn snap(&self, x: f64) -> f64 {
        let v = x * self.inv_grid;
        if v.abs() < Self::SNAP_FAST_BELOW {
            ((v + Self::SNAP_MAGIC) - Self::SNAP_MAGIC) * self.grid
        } else {
            v.round() * self.grid
        }
    }

    /// Wrap one coordinate into `[0, side)` and round it to the grid; returns the
    /// wrapped value and the number of box lengths `k` removed (`x ~ wrapped + k side`).
    #[inline]
    fn wrap_axis(&self, x: f64, side: f64) -> (f64, i32) {
        let mut k = (x / side).floor();
        let mut wrapped = self.snap(x - k * side);
        // Rounding can land on `side` or just below 0: fix by exact grid shifts.
        while wrapped >= side {
            wrapped -= side;
            k += 1.0;
        }
        while wrapped < 0.0 {
            wrapped += side;
            k -= 1.0;
        }
        (wrapped, k as i32)
    }

    /// Wrap a point into the box and onto the grid: returns `([x, y], [kx, ky])`
    /// with `point ~ wrapped + (kx lx, ky ly)`.
    #[inline]
    pub fn wrap(&self, p: [f64; 2]) -> ([f64; 2], [i32; 2]) {
        let (x, kx) = self.wrap_axis(p[0], self.lx);
        let (y, ky) = self.wrap_axis(p[1], self.ly);
        ([x, y], [kx, ky])
    }

    /// Whether `p` lies in the box, `[0, lx) x [0, ly)`.
    #[inline]
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= 0.0 && p[0] < self.lx && p[1] >= 0.0 && p[1] < self.ly
    }

    /// [`Self::wrap`] for a point already on the grid: the same result, with
    /// a fast path for the common case of a point inside the box (no
    /// division, no `floor`, which is a libm call on baseline x86-64).
    #[inline]
    pub fn wrap_grid_point(&self, p: [f64; 2]) -> ([f64; 2], [i32; 2]) {
        if self.contains(p) {
            // `+ 0.0` maps -0.0 to 0.0, as the slow path does.
            ([p[0] + 0.0, p[1] + 0.0], [0, 0])
        } else {
            self.wrap_outside(p)
        }
    }

    /// [`Self::wrap`] out of line: the rare case of [`Self::wrap_grid_point`],
    /// kept apart so that the common one inlines into the per-cell loops.
    #[cold]
    #[inline(never)]
    fn wrap_outside(&self, p: [f64; 2]) -> ([f64; 2], [i32; 2]) {
        self.wrap(p)
    }

    /// The minimum-image form of a separation vector.
    #[inline]
    pub fn minimum_image(&self, d: [f64; 2]) -> [f64; 2] {
        [
            d[0] - self.lx * (d[0] / self.lx).round(),
            d[1] - self.ly * (d[1] / self.ly).round(),
        ]
    }

    /// Coordinates of `p` shifted by the image offset `s` (exact for grid points).
    #[inline]
    pub fn shifted(&self, p: [f64; 2], s: [i32; 2]) -> [f64; 2] {
        [p[0] + s[0] as f64 * self.lx, p[1] + s[1] as f64 * self.ly]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_boxes() {
        assert!(PeriodicBox::new(0.0, 1.0).is_err());
        assert!(PeriodicBox::new(-1.0, 1.0).is_err());
        assert!(PeriodicBox::new(f64::NAN, 1.0).is_err());
        assert!(PeriodicBox::new(1.0, f64::INFINITY).is_err());
        assert!(matches!(
            PeriodicBox::new(1.0, 1e-14),
            Err(GeometryError::DegenerateBox { .. })
        ));
    }

    #[test]
    fn wrap_is_exact_and_in_range() {
        let b = PeriodicBox::new(1000f64.sqrt(), 7.3).unwrap();
        for &x in &[
            -1e-300,
            -0.0,
            0.0,
            b.lx(),
            b.lx() * 3.5,
            -b.lx() * 2.0 - 1e-3,
            1e6,
        ] {
            let ([wx, _], [kx, _]) = b.wrap([x, 0.0]);
            assert!((0.0..b.lx()).contains(&wx), "{x} -> {wx}");
            assert_eq!(b.snap(wx), wx);
            assert!((wx + kx as f64 * b.lx() - x).abs() <= 1e-9 * x.abs().max(1.0));
            // An image shift of a grid point is exact: shifting back recovers it.
            let s = wx + 5.0 * b.lx();
            assert_eq!(s - 5.0 * b.lx(), wx);
        }
    }

    #[test]
    fn grid_points_wrap_as_any_point_does() {
        let b = PeriodicBox::new(1000f64.sqrt(), 7.3).unwrap();
        let (lx, ly, h) = (b.lx(), b.ly(), b.grid());
        let xs = [
            -0.0,
            0.0,
            h,
            lx - h,
            lx,
            lx + h,
            -h,
            3.0 * lx + 5.0 * h,
            1.0,
        ];
        let ys = [-0.0, 0.0, h, ly - h, ly, -h, -2.0 * ly, 2.5];
        for &x in &xs {
            for &y in &ys {
                let p = [b.snap(x), b.snap(y)];
                let (fast, fast_k) = b.wrap_grid_point(p);
                let (slow, slow_k) = b.wrap(p);
                assert_eq!(fast_k, slow_k, "{p:?}");
                assert_eq!(fast.map(f64::to_bits), slow.map(f64::to_bits), "{p:?}");
            }
        }
    }

    #[test]
    fn fast_snap_matches_round() {
        let b = PeriodicBox::new(1000f64.sqrt(), 7.3).unwrap();
        for &x in &[
            0.1,
            -3.7,
            12.345678901234567,
            31.0,
            1e-20,
            -1e-9,
            1e20,
            0.5 * b.grid(),
        ] {
            assert_eq!(
                b.snap(x),
                (x / b.grid()).round_ties_even() * b.grid(),
                "{x}"
            );
        }
    }

    #[test]
    fn box_sides_change_by_less_than_grid() {
        let b = PeriodicBox::new(1000f64.sqrt(), 2.0).unwrap();
        assert!((b.lx() - 1000f64.sqrt()).abs() <= b.grid());
        assert_eq!(b.ly(), 2.0);
    }
}
