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
    /// A box of sides `lx` x `ly`. Both sides are rounded to the exact grid,
    /// which the longer side sets: the longer one changes by less than
    /// `2^-46` relative, the shorter one by less than `2^-46` times the
    /// aspect ratio (1.4e-12 at 100:1); [`PeriodicBox::lx`] returns the value
    /// used. A box so elongated that a side would change by more than
    /// [`Self::MAX_SNAP_CHANGE`] is refused
    /// ([`GeometryError::DegenerateBox`]).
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
        let change = |side: f64, snapped: f64| (snapped - side).abs() / side;
        let largest_change = change(lx, snapped_x).max(change(ly, snapped_y));
        if largest_change > Self::MAX_SNAP_CHANGE {
            return Err(GeometryError::DegenerateBox {
                lx,
                ly,
                grid,
                change: largest_change,
                max_change: Self::MAX_SNAP_CHANGE,
            });
        }
        Ok(Self {
            lx: snapped_x,
            ly: snapped_y,
            grid,
            inv_grid: 1.0 / grid,
        })
    }

    /// The largest relative change of a side that rounding it to the grid
    /// may make. A box of aspect ratio up to about 70,000 passes; beyond,
    /// the short side would hold too few grid steps to keep its length.
    pub const MAX_SNAP_CHANGE: f64 = 1e-9;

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

    /// The most box lengths a point may lie from the box: its image count
    /// must fit in an `i32` ([`Self::wrap`]).
    pub const MAX_IMAGES: f64 = i32::MAX as f64;

    /// Check a point given from outside before it is wrapped: its
    /// coordinates must be finite, and at most [`Self::MAX_IMAGES`] box
    /// lengths from the box (farther, its image count would not fit, and
    /// its wrapped position would keep hardly a digit).
    pub fn check_point(&self, index: usize, p: [f64; 2]) -> Result<(), GeometryError> {
        let [x, y] = p;
        if !(x.is_finite() && y.is_finite()) {
            return Err(GeometryError::NonFinite { index, x, y });
        }
        let reach = |v: f64, side: f64| (v / side).floor().abs() <= Self::MAX_IMAGES;
        if !(reach(x, self.lx) && reach(y, self.ly)) {
            return Err(GeometryError::FarOutside { index, x, y });
        }
        Ok(())
    }

    /// Wrap one coordinate into `[0, side)` and round it to the grid; returns the
    /// wrapped value and the number of box lengths `k` removed (`x ~ wrapped + k side`).
    #[inline]
    fn wrap_axis(&self, x: f64, side: f64) -> (f64, i32) {
        let mut k = (x / side).floor();
        if k.is_nan() || k.abs() > Self::MAX_IMAGES {
            return self.wrap_far(x, side);
        }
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

    /// [`Self::wrap_axis`] for a coordinate beyond [`Self::MAX_IMAGES`] box
    /// lengths, or not finite, which [`Self::check_point`] refuses: the exact
    /// remainder and a saturated count (NaN for a coordinate that is not
    /// finite), never the endless loop that shifting by the side would be
    /// once `k * side` loses the side's digits.
    #[cold]
    #[inline(never)]
    fn wrap_far(&self, x: f64, side: f64) -> (f64, i32) {
        let mut wrapped = self.snap(x.rem_euclid(side));
        if wrapped >= side {
            wrapped -= side;
        }
        (wrapped, if x > 0.0 { i32::MAX } else { i32::MIN })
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
    fn an_elongated_box_keeps_its_sides_or_is_refused() {
        // The short side's change grows with the aspect ratio, up to the
        // refusal; a square box's sides change by less than 2^-46.
        let unit = 2f64.powi(-46);
        for (lx, ly) in [(1000f64.sqrt(), 7.3), (100.0, 1.0 / 3.0), (1e4, 0.1)] {
            let b = PeriodicBox::new(lx, ly).unwrap();
            let aspect = lx.max(ly) / lx.min(ly);
            assert!((b.lx() - lx).abs() / lx <= unit * aspect);
            assert!((b.ly() - ly).abs() / ly <= unit * aspect);
            assert!((b.ly() - ly).abs() / ly <= PeriodicBox::MAX_SNAP_CHANGE);
        }
        let b = PeriodicBox::square(0.1).unwrap();
        assert!((b.lx() - 0.1).abs() / 0.1 < unit);
        // 1 x 1e-12 would have its short side cut by 0.5%.
        let err = PeriodicBox::new(1.0, 1e-12).unwrap_err().to_string();
        assert!(err.contains("too elongated"), "{err}");
        assert!(err.contains("would change a side by 5.2"), "{err}");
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

    #[test]
    fn far_and_non_finite_points_are_refused_and_wrap_without_hanging() {
        let b = PeriodicBox::new(4.0, 0.1).unwrap();
        // Beyond 2^31 box lengths, and where `x / side` or `k * side`
        // overflows (an endless loop once).
        for x in [1e12, -1e12, 1e300, -1e300, 1e308, f64::MAX, f64::MIN] {
            let err = b.check_point(3, [1.0, x]).unwrap_err();
            assert_eq!(
                err,
                GeometryError::FarOutside {
                    index: 3,
                    x: 1.0,
                    y: x
                }
            );
            let ([wx, wy], [kx, ky]) = b.wrap([x, x]);
            assert!((0.0..b.lx()).contains(&wx) && (0.0..b.ly()).contains(&wy));
            assert_eq!([kx, ky].map(i32::signum), [x.signum() as i32; 2]);
        }
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(matches!(
                b.check_point(0, [x, 1.0]),
                Err(GeometryError::NonFinite { .. })
            ));
            assert!(b.wrap([x, 1.0]).0[0].is_nan());
        }
        // Just inside the reach: accepted, and its count exact.
        let x = 1e9 * b.ly() + 0.05;
        assert!(b.check_point(0, [0.0, x]).is_ok());
        assert_eq!(b.wrap([0.0, x]).1[1], 1_000_000_000);
    }
}
