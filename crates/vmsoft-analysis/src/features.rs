//! The 34 structure features of the paper's Appendix (`docs/physics.md`
//! sec. 5) and the comparison descriptors of its Fig. `Qpercentile`.
//!
//! Features of cell `i`, in this order ([`FEATURE_NAMES`], layout
//! [`FEATURE_SET`]):
//!
//! * `F[0..24]`: the radial structure functions of Behler and Parrinello,
//!   `R(i; a) = sum_{j != i} exp(-(d_ij - mu_a)^2 / (2 sigma^2))`, with
//!   `sigma = 0.1` and `mu_a = 0.7, 0.8, ..., 3.0` ([`radial_features`]);
//! * `F[24]`: the number of Voronoi edges of cell `i`;
//! * `F[25]`: its shape index `p_i = P_i / sqrt(<A>)`;
//! * `F[26..34]`: the shape indices of its Voronoi neighbours, sorted
//!   ascending, the 8 smallest, 0 where there are fewer than 8
//!   ([`voronoi_features`]).
//!
//! # Units
//!
//! Distances `d_ij` are periodic minimum-image distances measured in units of
//! `sqrt(<A>)`, `<A> = lx ly / N` the mean cell area. For the paper's systems
//! (`A0 = 1`, box side `L = sqrt(N)`) this is the paper's unit; in general it
//! makes the features, and a softness model trained on them, independent of
//! the density (a configuration scaled by any factor has the same features).
//! The shape index is dimensionless by construction.
//!
//! The descriptors ([`descriptors`]) are *not* features: the paper compares
//! softness against them, and never trains on the minimum edge length.

use rayon::prelude::*;
use vmsoft_geometry::{PeriodicBox, PeriodicTriangulation, Tessellation};

use crate::error::invalid;
use crate::AnalysisError;

/// Number of radial structure functions (`F[0..24]`).
pub const N_RADIAL: usize = 24;

/// Number of Voronoi features (`F[24..34]`): edge count, own shape index and
/// the 8 smallest neighbour shape indices.
pub const N_VORONOI: usize = 10;

/// Total number of structure features per cell, `M = 34` in the Appendix.
pub const N_FEATURES: usize = N_RADIAL + N_VORONOI;

/// Number of neighbour shape indices among the Voronoi features (`F[26..34]`).
pub const N_NEIGHBOUR_SHAPES: usize = N_VORONOI - 2;

/// Width `sigma_0 = 0.1` of the radial Gaussians, in units of `sqrt(<A>)`.
pub const RADIAL_SIGMA: f64 = 0.1;

/// Centres `mu_a = 0.7, 0.8, ..., 3.0` (`a = 0..24`) of the radial Gaussians,
/// in units of `sqrt(<A>)` (the Appendix).
pub const RADIAL_CENTRES: [f64; N_RADIAL] = [
    0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.1, 2.2, 2.3, 2.4, 2.5,
    2.6, 2.7, 2.8, 2.9, 3.0,
];

/// Neighbours farther than `3.0 + 8.5 sigma = 3.85` (units of `sqrt(<A>)`)
/// are left out of the radial sums: each of their terms is below
/// `exp(-8.5^2 / 2) = 2.0e-16` (relative to a nearest-shell term of order 1).
pub const RADIAL_CUTOFF: f64 = RADIAL_CENTRES[N_RADIAL - 1] + 8.5 * RADIAL_SIGMA;

/// Identifier of this feature layout (order, units, cut-off), stored in model
/// files so that a model is never applied to features of another layout.
pub const FEATURE_SET: &str = "vmsoft-paper-34-v1";

/// Names of the 34 features, in layout order.
pub const FEATURE_NAMES: [&str; N_FEATURES] = [
    "radial_0.70",
    "radial_0.80",
    "radial_0.90",
    "radial_1.00",
    "radial_1.10",
    "radial_1.20",
    "radial_1.30",
    "radial_1.40",
    "radial_1.50",
    "radial_1.60",
    "radial_1.70",
    "radial_1.80",
    "radial_1.90",
    "radial_2.00",
    "radial_2.10",
    "radial_2.20",
    "radial_2.30",
    "radial_2.40",
    "radial_2.50",
    "radial_2.60",
    "radial_2.70",
    "radial_2.80",
    "radial_2.90",
    "radial_3.00",
    "edge_count",
    "shape_index",
    "neighbour_shape_index_1",
    "neighbour_shape_index_2",
    "neighbour_shape_index_3",
    "neighbour_shape_index_4",
    "neighbour_shape_index_5",
    "neighbour_shape_index_6",
    "neighbour_shape_index_7",
    "neighbour_shape_index_8",
];

/// Names of the [`Descriptors`] fields, in the order of [`Descriptors::columns`].
pub const DESCRIPTOR_NAMES: [&str; 4] = [
    "shape_index",
    "max_neighbour_shape_index",
    "mean_neighbour_shape_index",
    "min_edge_length",
];

/// Below this many cells every pass runs on the calling thread (the result is
/// the same either way).
const PARALLEL_MIN_CELLS: usize = 4096;

fn go_parallel(n: usize) -> bool {
    n >= PARALLEL_MIN_CELLS && rayon::current_num_threads() > 1
}

// ---------------------------------------------------------------------------
// Radial structure functions
// ---------------------------------------------------------------------------

/// The radial structure functions of every point (Appendix, first set):
///
/// `R(i; a) = sum_{j != i} exp(-(d_ij - mu_a)^2 / (2 sigma^2))`,
/// `sigma = RADIAL_SIGMA = 0.1`, `mu_a = RADIAL_CENTRES[a] = 0.7 + 0.1 a`,
///
/// with `d_ij` the periodic minimum-image distance between points `i` and `j`
/// in units of `sqrt(<A>) = sqrt(lx ly / N)` (see the module documentation).
/// Row `i` belongs to `points[i]`; points may have any real coordinates
/// (they are wrapped into the box, not rounded to its grid).
///
/// Pairs farther apart than [`RADIAL_CUTOFF`] are skipped, and inside the
/// cut-off each pair skips the centres with `|d_ij - mu_a| > 8.5 sigma`:
/// every skipped term is below `2.0e-16`, and every computed one is exact
/// to about `1e-15` relative (two table-driven exponentials per pair, see
/// `ExpTable`), so a sum differs from the infinite-precision value by far
/// less than `1e-12` of its magnitude. Neighbours are found with a cell list
/// (bins of side at least the cut-off): `O(N)` for a fixed density. Along a
/// side shorter than three cut-offs there is a single bin, i.e. a direct
/// minimum-image loop over all points, so every pair still counts once (the
/// nearest image only, also when the box is smaller than twice the cut-off).
///
/// Each pair is evaluated once and added to both cells. Work is split into
/// rows of bins, a decomposition fixed by the box and `N` alone, and the
/// partial sums are merged in a fixed order: the result is bit-for-bit the
/// same for any number of rayon threads.
///
/// Errors: fewer than 2 (or more than `u32::MAX`) points
/// ([`AnalysisError::InvalidInput`]), a NaN or infinite coordinate or a
/// point more than 2^31 box lengths out ([`AnalysisError::Geometry`] with
/// [`vmsoft_geometry::GeometryError::NonFinite`] or `FarOutside`, naming the
/// index).
pub fn radial_features(
    points: &[[f64; 2]],
    periodic_box: &PeriodicBox,
) -> Result<Vec<[f64; N_RADIAL]>, AnalysisError> {
    check_points(points, periodic_box)?;
    Ok(radial_kernel(points, periodic_box))
}

/// At least 2 points, at most `u32::MAX` of them, each finite and within
/// reach of the box ([`PeriodicBox::check_point`]).
fn check_points(points: &[[f64; 2]], periodic_box: &PeriodicBox) -> Result<(), AnalysisError> {
    if points.len() < 2 {
        return Err(invalid(format!(
            "structure features need at least 2 points, got {}",
            points.len()
        )));
    }
    if points.len() > u32::MAX as usize {
        return Err(invalid(format!(
            "structure features support at most {} points, got {}",
            u32::MAX,
            points.len()
        )));
    }
    for (index, &p) in points.iter().enumerate() {
        periodic_box.check_point(index, p)?;
    }
    Ok(())
}

/// `x` wrapped into `[0, side)`.
#[inline]
fn wrap(x: f64, side: f64) -> f64 {
    let w = x - side * (x / side).floor();
    if w >= side {
        w - side
    } else if w < 0.0 {
        w + side
    } else {
        w
    }
}

/// Half-width of the Gaussian window of one pair: the centres
/// `a0 - 8 ..= a0 + 8` around the nearest one, `a0 = round((d - mu_0) / sigma)`,
/// are evaluated; the others are more than 8.5 sigma away (terms below
/// `exp(-8.5^2 / 2) = 2.0e-16`, as for the cut-off).
const WINDOW_HALF: usize = 8;
/// Number of centres evaluated per pair.
const WINDOW: usize = 2 * WINDOW_HALF + 1;

/// Padded sums of one cell in a row task: the window of any pair inside the
/// cut-off (`a0` in `-7..=32`) fits without clipping; centre `a` is stored at
/// `a + PAD_LOW`, so a window starts at `a0 + 7`.
const PAD_LOW: usize = 15;
const PADDED: usize = 56;
/// Largest window start, `a0 = 32` (a pair at the cut-off).
const MAX_START: i64 = 39;

/// `1.5 * 2^52`: adding and removing it rounds to the nearest integer.
const MAGIC: f64 = 6_755_399_441_055_744.0;

/// `x` rounded to the nearest integer (ties to even), as a float and an
/// integer, for `|x| < 2^51`: two additions instead of a libm call and a
/// saturating conversion.
#[inline(always)]
fn round_to_integer(x: f64) -> (f64, i64) {
    let t = x + MAGIC;
    let k = t.to_bits() as i64 - MAGIC.to_bits() as i64;
    (t - MAGIC, k)
}

/// Bins of the neighbour search, points sorted by bin (row-major, rows along y).
struct CellList {
    lx: f64,
    ly: f64,
    nbx: usize,
    nby: usize,
    /// `start[b]..start[b + 1]`: sorted indices of the points in bin `b`.
    start: Vec<usize>,
    /// Wrapped coordinates in bin order.
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// Sorted index of every point (caller's order).
    rank: Vec<u32>,
    /// Bin row of every point (caller's order).
    row: Vec<u32>,
    /// Squared cut-off in box units.
    cutoff2: f64,
}

/// Number of bins along a side: one per cut-off, or a single bin (direct
/// minimum-image loop) when fewer than 3 fit.
fn bins_along(side: f64, cutoff: f64, n: usize) -> usize {
    let bins = (side / cutoff).floor();
    if bins >= 3.0 {
        // More bins than points only adds empty ones.
        (bins.min(n as f64) as usize).max(3)
    } else {
        1
    }
}

impl CellList {
    fn new(points: &[[f64; 2]], periodic_box: &PeriodicBox, scale: f64) -> Self {
        let (lx, ly) = (periodic_box.lx(), periodic_box.ly());
        let cutoff = RADIAL_CUTOFF / scale;
        let n = points.len();
        let nbx = bins_along(lx, cutoff, n);
        let nby = bins_along(ly, cutoff, n);
        let (fx, fy) = (nbx as f64 / lx, nby as f64 / ly);
        let mut wrapped = Vec::with_capacity(n);
        let mut bin = Vec::with_capacity(n);
        let mut start = vec![0usize; nbx * nby + 1];
        for p in points {
            let q = [wrap(p[0], lx), wrap(p[1], ly)];
            let bx = ((q[0] * fx) as usize).min(nbx - 1);
            let by = ((q[1] * fy) as usize).min(nby - 1);
            let b = by * nbx + bx;
            wrapped.push(q);
            bin.push(b);
            start[b + 1] += 1;
        }
        for b in 0..nbx * nby {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let (mut xs, mut ys) = (vec![0.0; n], vec![0.0; n]);
        let mut rank = vec![0u32; n];
        let mut row = vec![0u32; n];
        for i in 0..n {
            let b = bin[i];
            let c = fill[b];
            fill[b] += 1;
            xs[c] = wrapped[i][0];
            ys[c] = wrapped[i][1];
            rank[i] = c as u32;
            row[i] = (b / nbx) as u32;
        }
        Self {
            lx,
            ly,
            nbx,
            nby,
            start,
            xs,
            ys,
            rank,
            row,
            cutoff2: cutoff * cutoff,
        }
    }

    /// Sorted-index range of bin row `r`.
    fn row_range(&self, r: usize) -> (usize, usize) {
        (self.start[r * self.nbx], self.start[(r + 1) * self.nbx])
    }

    /// The half stencil: neighbour bin offsets such that every unordered pair
    /// of distinct neighbouring bins is visited exactly once (the bin itself
    /// is handled separately, with `j > i`). With a single bin along a side
    /// the offsets along it collapse to 0.
    fn half_stencil(&self) -> Vec<[isize; 2]> {
        let ox: &[isize] = if self.nbx >= 3 { &[-1, 0, 1] } else { &[0] };
        let oy: &[isize] = if self.nby >= 3 { &[0, 1] } else { &[0] };
        let mut offsets = Vec::new();
        for &dy in oy {
            for &dx in ox {
                if dy > 0 || dx > 0 {
                    offsets.push([dx, dy]);
                }
            }
        }
        offsets
    }
}

/// Partial sums of one row task: its own row's cells and the next row's.
struct RowSums {
    home: Vec<[f64; N_RADIAL]>,
    next: Vec<[f64; N_RADIAL]>,
}

/// Entries of [`ExpTable`] per unit of the argument.
const TABLE_STEPS: f64 = 128.0;

/// `exp(x)` for `x` in `[-1, 1]` from a table of `exp(k / 128)` and a
/// degree-5 polynomial for the remainder `|r| <= 1/256` (truncation below
/// `5e-18`, total error about 1 ulp): no libm call in the pair loop, and
/// only plain arithmetic on the table that libm fills once.
struct ExpTable {
    /// `exp(k / 128)` for `k = -128..=128`, at index `k + 128`.
    values: [f64; 257],
    /// `exp(-n^2 / 2)` for the window offsets `n = m - 8`, `m = 0..17`.
    window: [f64; WINDOW],
}

impl ExpTable {
    fn get() -> &'static ExpTable {
        static TABLE: std::sync::OnceLock<ExpTable> = std::sync::OnceLock::new();
        TABLE.get_or_init(|| ExpTable {
            values: std::array::from_fn(|i| ((i as f64 - 128.0) / TABLE_STEPS).exp()),
            window: std::array::from_fn(|m| {
                let n = m as f64 - WINDOW_HALF as f64;
                (-0.5 * n * n).exp()
            }),
        })
    }

    /// `exp(x)` for `-1 <= x <= 1`.
    #[inline(always)]
    fn exp(&self, x: f64) -> f64 {
        let (kf, k) = round_to_integer(x * TABLE_STEPS);
        // Exact: x and k / 128 agree to within 1/256.
        let r = x - kf * (1.0 / TABLE_STEPS);
        // exp(r) - 1 to r^5 in Estrin's form (short dependency chains); the
        // 1 is added last, as t + t q, so that only that sum rounds at the
        // full magnitude.
        let r2 = r * r;
        let q = r + r2 * ((0.5 + r * (1.0 / 6.0)) + r2 * (1.0 / 24.0 + r * (1.0 / 120.0)));
        let t = self.values[(k + 128).clamp(0, 256) as usize];
        t + t * q
    }

    /// The Gaussians of one pair at reduced distance `u = (d - mu_0) / sigma`
    /// (`u >= -7`): returns the padded position `a0 + 7` of the window's first
    /// centre and the terms for the centres `a = a0 - 8 ..= a0 + 8`, where
    /// `a0 = round(u)`.
    ///
    /// With `mu_a = mu_0 + a sigma` (centre spacing = width), `f = u - a0` in
    /// `[-1/2, 1/2]` and `n = a - a0`:
    /// `exp(-(u - a)^2 / 2) = exp(-f^2 / 2) * (e^f)^n * exp(-n^2 / 2)`,
    /// so two short exponentials and a division per pair give all the terms.
    /// The powers come from a shallow product tree; a term's relative error
    /// is about `(|n| + 2)` ulps, largest on the smallest terms.
    #[inline(always)]
    fn pair_terms(&self, u: f64) -> (usize, [f64; WINDOW]) {
        let (a0f, a0) = round_to_integer(u);
        let f = u - a0f;
        let g = self.exp(-0.5 * f * f);
        let b1 = self.exp(f);
        let c1 = 1.0 / b1;
        let (b2, c2) = (b1 * b1, c1 * c1);
        let (b3, c3) = (b2 * b1, c2 * c1);
        let (b4, c4) = (b2 * b2, c2 * c2);
        let (b5, c5) = (b4 * b1, c4 * c1);
        let (b6, c6) = (b3 * b3, c3 * c3);
        let (b7, c7) = (b4 * b3, c4 * c3);
        let (b8, c8) = (b4 * b4, c4 * c4);
        let powers = [
            c8, c7, c6, c5, c4, c3, c2, c1, 1.0, b1, b2, b3, b4, b5, b6, b7, b8,
        ];
        let mut w = [0.0; WINDOW];
        for m in 0..WINDOW {
            w[m] = g * self.window[m] * powers[m];
        }
        // The clamp never acts for u in [-7, 31.5 + rounding].
        ((a0 + 7).clamp(0, MAX_START) as usize, w)
    }
}

/// Add a pair's window to the padded sums of local cell `cell`.
#[inline(always)]
fn add_padded(sums: &mut [f64], cell: usize, start: usize, w: &[f64; WINDOW]) {
    let first = cell * PADDED + start;
    for (dst, src) in sums[first..first + WINDOW].iter_mut().zip(w) {
        *dst += src;
    }
}

/// Radial features of any non-empty point set (no validation; one point gives
/// zeros).
fn radial_kernel(points: &[[f64; 2]], periodic_box: &PeriodicBox) -> Vec<[f64; N_RADIAL]> {
    let n = points.len();
    if n < 2 {
        return vec![[0.0; N_RADIAL]; n];
    }
    // Distances in units of sqrt(<A>).
    let scale = (n as f64 / periodic_box.area()).sqrt();
    let cells = CellList::new(points, periodic_box, scale);
    let stencil = cells.half_stencil();
    let table = ExpTable::get();
    let row_task = |r: usize| match (cells.nbx >= 3, cells.nby >= 3) {
        (true, true) => row_sums::<false, false>(&cells, &stencil, table, scale, r),
        (true, false) => row_sums::<false, true>(&cells, &stencil, table, scale, r),
        (false, true) => row_sums::<true, false>(&cells, &stencil, table, scale, r),
        (false, false) => row_sums::<true, true>(&cells, &stencil, table, scale, r),
    };
    let rows: Vec<RowSums> = if go_parallel(n) {
        (0..cells.nby).into_par_iter().map(row_task).collect()
    } else {
        (0..cells.nby).map(row_task).collect()
    };
    // Complete each row's sums with the contributions of the row below (in
    // bin order, so memory is read sequentially), then gather in the
    // caller's order.
    let (mut homes, nexts): (Vec<_>, Vec<_>) = rows.into_iter().map(|r| (r.home, r.next)).unzip();
    if cells.nby >= 3 {
        let nby = cells.nby;
        let complete = |(r, home): (usize, &mut Vec<[f64; N_RADIAL]>)| {
            for (v, below) in home.iter_mut().zip(&nexts[(r + nby - 1) % nby]) {
                for a in 0..N_RADIAL {
                    v[a] += below[a];
                }
            }
        };
        if go_parallel(n) {
            homes.par_iter_mut().enumerate().for_each(complete);
        } else {
            homes.iter_mut().enumerate().for_each(complete);
        }
    }
    drop(nexts);
    let gather = |i: usize| {
        let r = cells.row[i] as usize;
        homes[r][cells.rank[i] as usize - cells.row_range(r).0]
    };
    if go_parallel(n) {
        (0..n).into_par_iter().map(gather).collect()
    } else {
        (0..n).map(gather).collect()
    }
}

/// One coordinate difference `q - p`: the minimum image when the side has a
/// single bin (`MIN_IMAGE`), else shifted by the stencil bin's image offset.
#[inline(always)]
fn separation<const MIN_IMAGE: bool>(q: f64, p: f64, shift: f64, side: f64, half: f64) -> f64 {
    let d = q - p;
    if MIN_IMAGE {
        if d > half {
            d - side
        } else if d < -half {
            d + side
        } else {
            d
        }
    } else {
        d + shift
    }
}

/// The pair sums of one row of bins: every pair `(i, j)` with `i` in row `r`
/// and `j` in the same bin (`j > i`) or a half-stencil bin. `MIN_X`, `MIN_Y`:
/// whether that side has a single bin (minimum image by comparison).
fn row_sums<const MIN_X: bool, const MIN_Y: bool>(
    cells: &CellList,
    stencil: &[[isize; 2]],
    table: &ExpTable,
    scale: f64,
    r: usize,
) -> RowSums {
    let (h0, h1) = cells.row_range(r);
    let (n0, n1) = if cells.nby >= 3 {
        cells.row_range((r + 1) % cells.nby)
    } else {
        (h1, h1)
    };
    let n_home = h1 - h0;
    // Padded sums of the home row's cells, then the next row's. Local index:
    // `j - h0` in the home row, and (except for the last row, whose next row
    // wraps around to row 0) also in the next one.
    let mut sums = vec![0.0; (n_home + n1 - n0) * PADDED];
    let local = |j: usize| -> usize {
        if (h0..h1).contains(&j) {
            j - h0
        } else {
            n_home + j - n0
        }
    };
    let (lx, ly) = (cells.lx, cells.ly);
    let (half_x, half_y) = (0.5 * lx, 0.5 * ly);
    let cutoff2 = cells.cutoff2;
    let inv_sigma = 1.0 / RADIAL_SIGMA;
    let (xs, ys) = (&cells.xs[..], &cells.ys[..]);
    // (local index, squared distance) of the pairs of the current cell.
    let mut candidates: Vec<(u32, f64)> = Vec::new();
    // Stencil bins: sorted range, local index of its first cell, image shift.
    let mut ranges: Vec<(usize, usize, usize, [f64; 2])> = Vec::with_capacity(stencil.len());
    for bx in 0..cells.nbx {
        let b = r * cells.nbx + bx;
        ranges.clear();
        let mut others = 0;
        for o in stencil {
            let (qx, qy) = (bx as isize + o[0], r as isize + o[1]);
            let (nbx, nby) = (cells.nbx as isize, cells.nby as isize);
            // A bin across the box edge holds images shifted by one side.
            let shift = [
                lx * (qx.div_euclid(nbx) as f64),
                ly * (qy.div_euclid(nby) as f64),
            ];
            let q = (qy.rem_euclid(nby) * nbx + qx.rem_euclid(nbx)) as usize;
            let (lo, hi) = (cells.start[q], cells.start[q + 1]);
            others += hi - lo;
            if lo < hi {
                ranges.push((lo, hi, local(lo), shift));
            }
        }
        let (b0, b1) = (cells.start[b], cells.start[b + 1]);
        for i in b0..b1 {
            let (px, py) = (xs[i], ys[i]);
            let total = others + (b1 - i - 1);
            if candidates.len() < total {
                candidates.resize(total, (0, 0.0));
            }
            // Branch-free gather of the pairs inside the cut-off.
            let mut len = 0;
            let mut gather = |lo: usize, hi: usize, id: usize, shift: [f64; 2]| {
                for j in lo..hi {
                    let dx = separation::<MIN_X>(xs[j], px, shift[0], lx, half_x);
                    let dy = separation::<MIN_Y>(ys[j], py, shift[1], ly, half_y);
                    let d2 = dx * dx + dy * dy;
                    candidates[len] = ((id + j - lo) as u32, d2);
                    len += usize::from(d2 <= cutoff2);
                }
            };
            let home_i = i - h0;
            gather(i + 1, b1, home_i + 1, [0.0; 2]);
            for &(lo, hi, id, shift) in &ranges {
                gather(lo, hi, id, shift);
            }
            for &(id, d2) in &candidates[..len] {
                let u = (d2.sqrt() * scale - RADIAL_CENTRES[0]) * inv_sigma;
                let (start, w) = table.pair_terms(u);
                add_padded(&mut sums, home_i, start, &w);
                add_padded(&mut sums, id as usize, start, &w);
            }
        }
    }
    let unpad = |c: usize| -> [f64; N_RADIAL] {
        let first = c * PADDED + PAD_LOW;
        sums[first..first + N_RADIAL]
            .try_into()
            .expect("24 sums per cell")
    };
    RowSums {
        home: (0..n_home).map(unpad).collect(),
        next: (n_home..n_home + n1 - n0).map(unpad).collect(),
    }
}

// ---------------------------------------------------------------------------
// Voronoi features and descriptors
// ---------------------------------------------------------------------------

/// Calls `f(neighbour, slot)` for every Voronoi edge of cell `i` of nonzero
/// length, counter-clockwise: `slot` is the edge's first polygon vertex, and
/// `neighbour` the cell across it. A neighbour that shares several edges
/// (only in tiny systems) is visited once per edge.
#[inline]
fn for_each_edge(tess: &Tessellation, i: usize, mut f: impl FnMut(usize, usize)) {
    let tri = tess.triangulation();
    let fans = tri.fans();
    let lengths = &tess.geometry().edge_lengths;
    for s in fans.row(i) {
        if lengths[s] > 0.0 {
            let (t, k) = PeriodicTriangulation::unpack_corner(fans.corners[s]);
            // The neighbour across the edge from vertex s to s + 1 is the
            // corner before k (see `PeriodicTriangulation::neighbours_of`).
            let j = tri.triangles()[t][(k + 2) % 3] as usize;
            f(j, s);
        }
    }
}

/// Map cells to rows, in parallel for large systems (same result either way).
fn map_cells<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    if go_parallel(n) {
        (0..n).into_par_iter().map(f).collect()
    } else {
        (0..n).map(f).collect()
    }
}

/// The 10 Voronoi features of every cell (Appendix, second set):
///
/// * `[0]`: the number of Voronoi edges of cell `i` with nonzero length (as
///   [`Tessellation::edge_counts`]`(0.0)`: the zero-length edges of a
///   degenerate vertex, e.g. on a square lattice, are not polygon sides);
/// * `[1]`: the shape index `p_i = P_i / sqrt(<A>)`, `<A> = lx ly / N`;
/// * `[2..10]`: the shape indices `p_j` of the neighbours across those edges,
///   sorted ascending, the 8 smallest; 0 where the cell has fewer than 8.
pub fn voronoi_features(tessellation: &Tessellation) -> Vec<[f64; N_VORONOI]> {
    let p = tessellation.shape_indices();
    let n = p.len();
    map_cells(n, |i| {
        let mut row = [0.0; N_VORONOI];
        let mut count = 0usize;
        // The 8 smallest neighbour shape indices, kept sorted by insertion.
        let mut smallest = [f64::INFINITY; N_NEIGHBOUR_SHAPES];
        for_each_edge(tessellation, i, |j, _| {
            count += 1;
            let v = p[j];
            if v < smallest[N_NEIGHBOUR_SHAPES - 1] {
                let mut k = N_NEIGHBOUR_SHAPES - 1;
                while k > 0 && smallest[k - 1] > v {
                    smallest[k] = smallest[k - 1];
                    k -= 1;
                }
                smallest[k] = v;
            }
        });
        row[0] = count as f64;
        row[1] = p[i];
        for (dst, &v) in row[2..].iter_mut().zip(&smallest) {
            *dst = if v.is_finite() { v } else { 0.0 };
        }
        row
    })
}

/// All 34 structure features of every cell of a tessellation: the radial
/// functions ([`radial_features`]) of its positions (as wrapped and rounded
/// to the box grid by the tessellation) followed by [`voronoi_features`].
/// A single-cell tessellation has no pairs: its radial features are 0.
pub fn features(tessellation: &Tessellation) -> Vec<[f64; N_FEATURES]> {
    let tri = tessellation.triangulation();
    let radial = radial_kernel(tri.positions(), tri.periodic_box());
    let voronoi = voronoi_features(tessellation);
    radial
        .iter()
        .zip(&voronoi)
        .map(|(r, v)| {
            let mut row = [0.0; N_FEATURES];
            row[..N_RADIAL].copy_from_slice(r);
            row[N_RADIAL..].copy_from_slice(v);
            row
        })
        .collect()
}

/// Tessellate `points` and return [`features`] of the result.
///
/// Errors: fewer than 2 points ([`AnalysisError::InvalidInput`]); a
/// non-finite coordinate or coinciding points ([`AnalysisError::Geometry`]).
pub fn features_of_points(
    points: &[[f64; 2]],
    periodic_box: &PeriodicBox,
) -> Result<Vec<[f64; N_FEATURES]>, AnalysisError> {
    check_points(points, periodic_box)?;
    let tessellation = Tessellation::new(points, *periodic_box)?;
    Ok(features(&tessellation))
}

/// Local structure measures that softness is compared against (paper
/// Sec. III, Fig. `Qpercentile`); not features. One entry per cell, in the
/// tessellation's cell order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Descriptors {
    /// Own shape index `p_i = P_i / sqrt(<A>)`.
    pub shape_index: Vec<f64>,
    /// `p_hn`: the largest shape index among the neighbours across nonzero
    /// edges (0 for a cell without any, which a valid tessellation never has).
    pub max_neighbour_shape_index: Vec<f64>,
    /// The mean shape index of the same neighbours (each edge counts once).
    pub mean_neighbour_shape_index: Vec<f64>,
    /// `l_min`: the shortest Voronoi edge among the cell's own edges and the
    /// edges that touch its vertices, in the tessellation's length unit.
    pub min_edge_length: Vec<f64>,
}

impl Descriptors {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.shape_index.len()
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.shape_index.is_empty()
    }

    /// The four columns in [`DESCRIPTOR_NAMES`] order.
    pub fn columns(&self) -> [&[f64]; 4] {
        [
            &self.shape_index,
            &self.max_neighbour_shape_index,
            &self.mean_neighbour_shape_index,
            &self.min_edge_length,
        ]
    }
}

/// The comparison descriptors of every cell:
///
/// * `p_i = P_i / sqrt(<A>)`;
/// * `p_hn(i) = max_j p_j` and `mean_j p_j` over the neighbours `j` across
///   the cell's nonzero-length edges (the neighbours of [`voronoi_features`]);
/// * `l_min(i)`: the shortest edge among the cell's own edges and the edges
///   that touch its vertices. Each vertex of cell `i` is a Delaunay triangle
///   `(i, j, k)`; the three Voronoi edges meeting there are two of `i`'s and
///   the `j-k` edge, so `l_min(i)` is the minimum, over the triangles around
///   `i`, of their three dual edge lengths. A T1 that removes any of these
///   edges changes `i`'s neighbourhood (the paper's Sec. III). Zero-length
///   (degenerate) edges are included: a zero edge is exactly an ongoing T1,
///   so `l_min = 0` there. Unlike the features, `l_min` is in the
///   tessellation's absolute length unit, not rescaled by `sqrt(<A>)`.
pub fn descriptors(tessellation: &Tessellation) -> Descriptors {
    let p = tessellation.shape_indices();
    let n = p.len();
    let tri = tessellation.triangulation();
    let fans = tri.fans();
    let lengths = &tessellation.geometry().edge_lengths;
    let rows = map_cells(n, |i| {
        let (mut max, mut sum, mut count) = (f64::NEG_INFINITY, 0.0, 0usize);
        for_each_edge(tessellation, i, |j, _| {
            max = max.max(p[j]);
            sum += p[j];
            count += 1;
        });
        let mut l_min = f64::INFINITY;
        for s in fans.row(i) {
            let (t, k) = PeriodicTriangulation::unpack_corner(fans.corners[s]);
            // Own edge from vertex s to s + 1; the edges from s - 1 to s are
            // the previous slots' own edges. The j-k edge of triangle t is
            // the edge that starts at t in the fan of corner k - 1.
            let opposite = fans.slot_of_corner[t][(k + 2) % 3] as usize;
            l_min = l_min.min(lengths[s]).min(lengths[opposite]);
        }
        if count == 0 {
            (p[i], 0.0, 0.0, l_min)
        } else {
            (p[i], max, sum / count as f64, l_min)
        }
    });
    let mut d = Descriptors {
        shape_index: Vec::with_capacity(n),
        max_neighbour_shape_index: Vec::with_capacity(n),
        mean_neighbour_shape_index: Vec::with_capacity(n),
        min_edge_length: Vec::with_capacity(n),
    };
    for (a, b, c, l) in rows {
        d.shape_index.push(a);
        d.max_neighbour_shape_index.push(b);
        d.mean_neighbour_shape_index.push(c);
        d.min_edge_length.push(l);
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centres_are_evenly_spaced_by_sigma() {
        // The two-exponential kernel relies on mu_a = mu_0 + a sigma.
        for (a, &mu) in RADIAL_CENTRES.iter().enumerate() {
            assert!((mu - (0.7 + a as f64 * RADIAL_SIGMA)).abs() < 1e-14, "{a}");
            assert_eq!(FEATURE_NAMES[a], format!("radial_{mu:.2}"));
        }
        assert_eq!(N_FEATURES, 34);
        assert!((RADIAL_CUTOFF - 3.85).abs() < 1e-15);
    }

    #[test]
    fn table_exp_is_accurate() {
        let table = ExpTable::get();
        for k in -20000..20000 {
            let x = k as f64 / 20000.0;
            let (got, expected) = (table.exp(x), x.exp());
            assert!(
                (got - expected).abs() <= 4e-16 * expected,
                "{x}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn pair_terms_match_direct_gaussians() {
        let table = ExpTable::get();
        for k in 0..=4000 {
            let d = k as f64 * (RADIAL_CUTOFF / 4000.0);
            let u = (d - RADIAL_CENTRES[0]) / RADIAL_SIGMA;
            let (start, w) = table.pair_terms(u);
            let mut sums = [0.0; PADDED];
            add_padded(&mut sums, 0, start, &w);
            for a in 0..N_RADIAL {
                let z = (d - RADIAL_CENTRES[a]) / RADIAL_SIGMA;
                let direct = (-0.5 * z * z).exp();
                // u carries an absolute rounding error of a few 1e-15, which a
                // term amplifies by |z|: relative error up to ~3e-14 far out.
                // Terms outside the window (|z| > 8.5) are below 2.1e-16.
                let got = sums[a + PAD_LOW];
                assert!(
                    (got - direct).abs() <= 1e-13 * direct + 2.1e-16,
                    "{d} {a}: {got} vs {direct}"
                );
            }
        }
    }

    #[test]
    fn rounding_trick_matches_round_ties_even() {
        for &x in &[
            -7.0, -6.5, -0.5, 0.0, 0.49, 0.5, 1.5, 31.5, 32.49, -127.9, 128.0,
        ] {
            let (f, k) = round_to_integer(x);
            assert_eq!(f, f64::round_ties_even(x), "{x}");
            assert_eq!(k as f64, f, "{x}");
        }
    }
}
