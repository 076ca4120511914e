//! Single-cell relaxation functions and the relaxation time `tau_alpha`
//! (the paper's Sec. III E and Fig. "StrDyn"(c), where
//! `Q(tau_alpha) = 1/e`; `docs/physics.md` sec. 8).
//!
//! Input is a trajectory of *unwrapped* cell positions (periodic images
//! already undone), `frames[t][i]` the position of cell `i` in frame `t`,
//! with all frames equally spaced in time by `frame_interval` (in the
//! simulation's time unit; a lag of `l` frames is the time `l *
//! frame_interval`). Every correlator is averaged over the `N` cells and
//! over the time origins `t0 = 0, s, 2s, ... <= F - 1 - l`, every
//! `s`-th frame (`origin_stride`; `s = 1` takes them all):
//!
//! - [`self_intermediate_scattering`]:
//!   `F_s(k, t) = < (1/N) sum_i cos(k . dr_i(t)) >`, averaged over the
//!   direction of `k` exactly, which in 2D gives `J0(k |dr_i(t)|)`;
//! - [`self_overlap`]: `Q(t) = < (1/N) sum_i Theta(a - |dr_i(t)|) >`;
//! - [`mean_squared_displacement`]: `< (1/N) sum_i |dr_i(t)|^2 >`;
//!
//! with `dr_i(t) = r_i(t0 + t) - r_i(t0)`. In 2D, long-wavelength
//! (Mermin-Wagner) fluctuations move whole regions and blur these measures;
//! all three accept cage neighbours and then use the cage-relative
//! displacement `dr_i - (1/|C_i|) sum_{j in C_i} dr_j` over the same
//! interval, `C_i` the Voronoi neighbours of `i` at the time origin.
//! [`relaxation_functions`] computes all of them in one pass;
//! [`relaxation_time`] reads `tau_alpha` off a correlator.

use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::error::invalid;
use crate::AnalysisError;

/// Cage neighbours of every cell in one frame, in compressed sparse rows:
/// the neighbours of cell `i` are `cells[start[i]..start[i + 1]]` (its
/// Voronoi neighbours in that frame). `start` has `N + 1` entries,
/// `start[0] = 0`, `start[N] = cells.len()`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct CageNeighbours {
    /// Row offsets into `cells`, `N + 1` non-decreasing values.
    pub start: Vec<usize>,
    /// Neighbour indices, concatenated over cells.
    pub cells: Vec<u32>,
}

impl CageNeighbours {
    /// Builds the rows from one neighbour list per cell.
    pub fn from_lists(lists: &[Vec<u32>]) -> Self {
        let mut start = Vec::with_capacity(lists.len() + 1);
        let mut cells = Vec::with_capacity(lists.iter().map(Vec::len).sum());
        start.push(0);
        for list in lists {
            cells.extend_from_slice(list);
            start.push(cells.len());
        }
        Self { start, cells }
    }

    /// Number of cells (rows).
    pub fn n_cells(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// The neighbours of cell `i`.
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.cells[self.start[i]..self.start[i + 1]]
    }

    fn validate(&self, n_cells: usize, frame: usize) -> Result<(), AnalysisError> {
        if self.start.len() != n_cells + 1 {
            return Err(invalid(format!(
                "cage neighbours of frame {frame}: {} row offsets for {n_cells} cells (need {})",
                self.start.len(),
                n_cells + 1
            )));
        }
        if self.start[0] != 0
            || self.start[n_cells] != self.cells.len()
            || self.start.windows(2).any(|w| w[0] > w[1])
        {
            return Err(invalid(format!(
                "cage neighbours of frame {frame}: row offsets must rise from 0 to {}",
                self.cells.len()
            )));
        }
        if let Some(&bad) = self.cells.iter().find(|&&c| c as usize >= n_cells) {
            return Err(invalid(format!(
                "cage neighbours of frame {frame}: cell index {bad} out of range for {n_cells} cells"
            )));
        }
        Ok(())
    }
}

/// A time correlation function sampled at a set of lags.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Correlator {
    /// Lags in frames, in the order requested.
    pub lag_frames: Vec<usize>,
    /// Lags in time units, `lag_frames * frame_interval`.
    pub lag_times: Vec<f64>,
    /// The correlator at each lag, averaged over cells and time origins.
    pub values: Vec<f64>,
    /// Number of time origins averaged at each lag, `ceil((F - lag) / s)`
    /// for an origin stride `s` (`F - lag` with every frame an origin).
    pub origins: Vec<usize>,
    /// Whether cage-relative displacements were used.
    pub cage_relative: bool,
}

/// `1 / (k!)^2` for `k = 0, ..., 11`, correctly rounded: the coefficients of
/// `J0(x)` as a power series in `-x^2 / 4`.
const J0_SERIES: [f64; 12] = [
    1.0,
    1.0,
    0.25,
    0.027777777777777776,
    0.001736111111111111,
    6.944444444444444e-05,
    1.9290123456790124e-06,
    3.936759889140842e-08,
    6.151187326782565e-10,
    7.594058428126624e-12,
    7.594058428126623e-14,
    6.276081345559193e-16,
];

/// Bessel function of the first kind of order zero, `J0(x)`, absolute
/// error below `5e-15` (tested on `[0, 60]` and beyond): the power series
/// `sum_k (-x^2/4)^k / (k!)^2` for `|x| <= 2`, its first twelve terms by
/// Horner's rule (the next is below `5e-18` there; a fixed number of
/// steps with no division, where a loop that stopped on a small term was
/// slower by its divisions and its mispredicted exits); for `2 < |x| < 25`, a
/// Chebyshev series of degree 12 on each unit interval, its coefficients
/// computed in 50-digit arithmetic (`scripts/bessel_table.py`); Hankel's
/// asymptotic expansion `sqrt(2/(pi x)) [P cos(x - pi/4) - Q sin(x - pi/4)]`
/// beyond. The table replaced Miller's backward recurrence, whose
/// `1.5 x + 40` steps (a division each) made this function 30-40% of a
/// whole analysis of a long run.
/// It is the angular average of `cos(k . r)` over directions of `k` in 2D:
/// `(1/2pi) int cos(k r cos phi) dphi = J0(k r)`.
pub fn bessel_j0(x: f64) -> f64 {
    use crate::bessel_table::{J0_CHEBYSHEV, J0_TABLE_END, J0_TABLE_START};
    let x = x.abs();
    if x.is_nan() {
        return f64::NAN;
    }
    if x.is_infinite() {
        return 0.0;
    }
    if x <= 2.0 {
        let v = -0.25 * x * x;
        let (last, rest) = J0_SERIES.split_last().expect("twelve terms");
        rest.iter().rev().fold(*last, |p, &c| p * v + c)
    } else if x < J0_TABLE_END {
        // Clenshaw's recurrence on the unit interval that holds x.
        let a = x.floor();
        let c = &J0_CHEBYSHEV[(a - J0_TABLE_START) as usize];
        let t = 2.0 * (x - a) - 1.0;
        let (mut b1, mut b2) = (0.0f64, 0.0f64);
        for &ck in c[1..].iter().rev() {
            let b0 = 2.0 * t * b1 - b2 + ck;
            b2 = b1;
            b1 = b0;
        }
        t * b1 - b2 + c[0]
    } else {
        let y = 8.0 * x;
        let (mut p, mut q) = (1.0f64, 0.0f64);
        let mut term = 1.0f64;
        for k in 1..200usize {
            let next = term * ((2 * k - 1) * (2 * k - 1)) as f64 / (k as f64 * y);
            if next >= term || next < 1e-18 {
                break;
            }
            term = next;
            // P = t0 - t2 + t4 - ...; Q = -t1 + t3 - t5 + ...
            if k % 2 == 0 {
                p += if (k / 2) % 2 == 0 { term } else { -term };
            } else {
                q += if k.div_ceil(2) % 2 == 0 { term } else { -term };
            }
        }
        let (s, c) = x.sin_cos();
        let r = std::f64::consts::FRAC_1_SQRT_2;
        let cos_chi = (c + s) * r;
        let sin_chi = (s - c) * r;
        (2.0 / (std::f64::consts::PI * x)).sqrt() * (p * cos_chi - q * sin_chi)
    }
}

/// How many frames `0, stride, 2 stride, ...` lie in `0..frames`.
fn origin_count(frames: usize, stride: usize) -> usize {
    frames.div_ceil(stride)
}

/// Checks the trajectory and returns the number of cells.
fn validate(
    frames: &[Vec<[f64; 2]>],
    frame_interval: f64,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
) -> Result<usize, AnalysisError> {
    if frames.is_empty() {
        return Err(AnalysisError::TooFewSamples(
            "relaxation: the trajectory has no frames".into(),
        ));
    }
    let n = frames[0].len();
    if n == 0 {
        return Err(AnalysisError::TooFewSamples(
            "relaxation: the trajectory has no cells".into(),
        ));
    }
    if let Some(t) = frames.iter().position(|f| f.len() != n) {
        return Err(invalid(format!(
            "relaxation: frame {t} has {} cells, frame 0 has {n}",
            frames[t].len()
        )));
    }
    crate::rearrangements::check_finite_frames("relaxation", frames)?;
    if !(frame_interval.is_finite() && frame_interval > 0.0) {
        return Err(invalid(format!(
            "relaxation: the frame interval must be finite and positive, got {frame_interval}"
        )));
    }
    if let Some(&lag) = lags.iter().find(|&&l| l >= frames.len()) {
        return Err(invalid(format!(
            "relaxation: lag {lag} frames needs more than the {} frames given",
            frames.len()
        )));
    }
    if origin_stride == 0 {
        return Err(invalid(
            "relaxation: the origin stride must be at least 1, got 0".to_string(),
        ));
    }
    if let Some(cage) = cage {
        let origins = origin_count(frames.len(), origin_stride);
        if cage.len() != origins {
            return Err(invalid(format!(
                "relaxation: {} cage neighbour lists for {origins} origin frames ({} frames, \
                 every {origin_stride}-th; need one per origin frame)",
                cage.len(),
                frames.len()
            )));
        }
        for (o, c) in cage.iter().enumerate() {
            c.validate(n, o * origin_stride)?;
        }
    }
    Ok(n)
}

/// Refuses an overlap cut-off that is not finite and positive.
fn check_cutoff(cutoff: f64) -> Result<(), AnalysisError> {
    if cutoff.is_finite() && cutoff > 0.0 {
        Ok(())
    } else {
        Err(invalid(format!(
            "overlap cutoff must be finite and positive, got {cutoff}"
        )))
    }
}

/// Refuses a wave number that is not finite.
fn check_wave_number(k: f64) -> Result<(), AnalysisError> {
    if k.is_finite() {
        Ok(())
    } else {
        Err(invalid(format!("wave number must be finite, got {k}")))
    }
}

/// Cell `i`'s displacement relative to the mean displacement of its cage
/// `list` (its own, for an empty cage).
#[inline]
fn relative_to_cage(dr: &[[f64; 2]], i: usize, list: &[u32]) -> [f64; 2] {
    if list.is_empty() {
        return dr[i];
    }
    let (mut mx, mut my) = (0.0, 0.0);
    for &j in list {
        mx += dr[j as usize][0];
        my += dr[j as usize][1];
    }
    let inv = 1.0 / list.len() as f64;
    [dr[i][0] - mx * inv, dr[i][1] - my * inv]
}

/// A correlator's record from its values at `lags`.
fn correlator_of(
    lags: &[usize],
    frame_interval: f64,
    values: Vec<f64>,
    origins: Vec<usize>,
    cage_relative: bool,
) -> Correlator {
    Correlator {
        lag_frames: lags.to_vec(),
        lag_times: lags.iter().map(|&l| l as f64 * frame_interval).collect(),
        values,
        origins,
        cage_relative,
    }
}

/// Per lag, the averages over cells and the time origins `0, s, 2s, ...`
/// of `K` terms of each displacement: of the displacements themselves
/// (`plain`, empty unless asked for) and of the cage-relative ones
/// (`caged`, empty without cages).
struct Averages<const K: usize> {
    plain: [Vec<f64>; K],
    caged: [Vec<f64>; K],
    origins: Vec<usize>,
}

/// [`Averages`] of `terms(dr)` for `frames` of `n` cells (checked by
/// [`validate`]); parallel over time origins, combined in origin order
/// (deterministic for any number of threads). Each sum starts at -0.0 and
/// adds cells in order, as `Iterator::sum` does, so the separate functions
/// and [`relaxation_functions`] agree bit for bit.
fn correlate_terms<const K: usize, F>(
    frames: &[Vec<[f64; 2]>],
    n: usize,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
    plain: bool,
    terms: F,
) -> Averages<K>
where
    F: Fn(f64, f64) -> [f64; K] + Sync,
{
    let mut averages = Averages {
        plain: std::array::from_fn(|_| Vec::new()),
        caged: std::array::from_fn(|_| Vec::new()),
        origins: Vec::with_capacity(lags.len()),
    };
    for &lag in lags {
        let n_origins = origin_count(frames.len() - lag, origin_stride);
        let per_origin: Vec<([f64; K], [f64; K])> = (0..n_origins)
            .into_par_iter()
            .map_init(Vec::new, |dr: &mut Vec<[f64; 2]>, o| {
                let t0 = o * origin_stride;
                let (a, b) = (&frames[t0], &frames[t0 + lag]);
                dr.clear();
                dr.extend((0..n).map(|i| [b[i][0] - a[i][0], b[i][1] - a[i][1]]));
                let (mut own_sums, mut cage_sums) = ([-0.0; K], [-0.0; K]);
                for i in 0..n {
                    let own = plain.then(|| terms(dr[i][0], dr[i][1]));
                    if let Some(own) = own {
                        for (s, v) in own_sums.iter_mut().zip(own) {
                            *s += v;
                        }
                    }
                    if let Some(cage) = cage {
                        let list = cage[o].neighbours(i);
                        let relative = match own {
                            Some(own) if list.is_empty() => own,
                            _ => {
                                let [dx, dy] = relative_to_cage(dr, i, list);
                                terms(dx, dy)
                            }
                        };
                        for (s, v) in cage_sums.iter_mut().zip(relative) {
                            *s += v;
                        }
                    }
                }
                (
                    own_sums.map(|s| s / n as f64),
                    cage_sums.map(|s| s / n as f64),
                )
            })
            .collect();
        for c in 0..K {
            let mean = |caged: bool| {
                let term = |p: &([f64; K], [f64; K])| if caged { p.1[c] } else { p.0[c] };
                per_origin.iter().map(term).sum::<f64>() / n_origins as f64
            };
            if plain {
                averages.plain[c].push(mean(false));
            }
            if cage.is_some() {
                averages.caged[c].push(mean(true));
            }
        }
        averages.origins.push(n_origins);
    }
    averages
}

/// Averages `f(dr)` over cells and the time origins `0, s, 2s, ...` for
/// every lag, cage-relative with `cage`.
fn correlate<F>(
    frames: &[Vec<[f64; 2]>],
    frame_interval: f64,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
    f: F,
) -> Result<Correlator, AnalysisError>
where
    F: Fn(f64, f64) -> f64 + Sync,
{
    let n = validate(frames, frame_interval, lags, origin_stride, cage)?;
    let averages = correlate_terms(
        frames,
        n,
        lags,
        origin_stride,
        cage,
        cage.is_none(),
        |dx, dy| [f(dx, dy)],
    );
    let [values] = if cage.is_some() {
        averages.caged
    } else {
        averages.plain
    };
    Ok(correlator_of(
        lags,
        frame_interval,
        values,
        averages.origins,
        cage.is_some(),
    ))
}

/// Self-intermediate scattering function (`docs/physics.md` sec. 8):
/// `F_s(k, t) = < (1/N) sum_i J0(k |dr_i(t)|) >`, the 2D average of
/// `cos(k . dr_i)` over the directions of a wave vector of modulus `k`,
/// averaged over cells and time origins. `frames` are unwrapped
/// positions spaced by `frame_interval`; `lags` in frames (each smaller than
/// the number of frames; give them increasing for [`relaxation_time`]);
/// the time origins are frames `0, s, 2s, ...` with `s = origin_stride`
/// (at least 1; `s` times fewer origins, `s` times less work);
/// `cage`, when given, holds one [`CageNeighbours`] per origin frame
/// (`ceil(F / s)` of them: the neighbours at frames `0, s, 2s, ...`) and switches to
/// cage-relative displacements (cells without neighbours keep their own
/// displacement). The usual `k = 2 pi / sigma` with `sigma` the cell
/// spacing (`~1` at unit density).
pub fn self_intermediate_scattering(
    frames: &[Vec<[f64; 2]>],
    frame_interval: f64,
    k: f64,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
) -> Result<Correlator, AnalysisError> {
    check_wave_number(k)?;
    correlate(
        frames,
        frame_interval,
        lags,
        origin_stride,
        cage,
        |dx, dy| bessel_j0(k * (dx * dx + dy * dy).sqrt()),
    )
}

/// Self-overlap (paper Fig. "StrDyn"(c), `Q(tau_alpha) = 1/e`):
/// `Q(t) = < (1/N) sum_i Theta(a - |dr_i(t)|) >`, the fraction of cells
/// that moved less than `a = cutoff` (strictly; the paper's choice is
/// `a = 0.5` cell spacings at unit density). Arguments as for
/// [`self_intermediate_scattering`].
pub fn self_overlap(
    frames: &[Vec<[f64; 2]>],
    frame_interval: f64,
    cutoff: f64,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
) -> Result<Correlator, AnalysisError> {
    check_cutoff(cutoff)?;
    let a2 = cutoff * cutoff;
    correlate(
        frames,
        frame_interval,
        lags,
        origin_stride,
        cage,
        |dx, dy| {
            if dx * dx + dy * dy < a2 {
                1.0
            } else {
                0.0
            }
        },
    )
}

/// Mean squared displacement `< (1/N) sum_i |dr_i(t)|^2 >` (`4 D t` for
/// diffusion in 2D). Arguments as for [`self_intermediate_scattering`].
pub fn mean_squared_displacement(
    frames: &[Vec<[f64; 2]>],
    frame_interval: f64,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
) -> Result<Correlator, AnalysisError> {
    correlate(
        frames,
        frame_interval,
        lags,
        origin_stride,
        cage,
        |dx, dy| dx * dx + dy * dy,
    )
}

/// The three relaxation functions, plain and (with cage neighbours)
/// cage-relative, as [`relaxation_functions`] computes them in one pass.
#[derive(Debug, Clone)]
pub struct RelaxationFunctions {
    /// [`self_overlap`].
    pub overlap: Correlator,
    /// [`self_intermediate_scattering`].
    pub scattering: Correlator,
    /// [`mean_squared_displacement`].
    pub msd: Correlator,
    /// The three cage-relative, `[overlap, scattering, msd]`, when cage
    /// neighbours were given.
    pub cage_relative: Option<[Correlator; 3]>,
}

/// [`self_overlap`] (cut-off `cutoff`), [`self_intermediate_scattering`]
/// (wave number `k`) and [`mean_squared_displacement`], and with `cage`
/// their cage-relative forms as well, in one pass over the time origins
/// and cells: each displacement, and each cage's mean displacement, is
/// formed once instead of once per function (six passes with cages). The
/// values are those of the separate functions bit for bit; the arguments
/// as theirs.
pub fn relaxation_functions(
    frames: &[Vec<[f64; 2]>],
    frame_interval: f64,
    cutoff: f64,
    k: f64,
    lags: &[usize],
    origin_stride: usize,
    cage: Option<&[CageNeighbours]>,
) -> Result<RelaxationFunctions, AnalysisError> {
    check_cutoff(cutoff)?;
    check_wave_number(k)?;
    let n = validate(frames, frame_interval, lags, origin_stride, cage)?;
    let a2 = cutoff * cutoff;
    // Per cell: [overlap, scattering, msd] of a displacement, with the
    // same operations as the separate functions' closures.
    let terms = |dx: f64, dy: f64| {
        let r2 = dx * dx + dy * dy;
        [
            if r2 < a2 { 1.0 } else { 0.0 },
            bessel_j0(k * r2.sqrt()),
            r2,
        ]
    };
    let averages = correlate_terms(frames, n, lags, origin_stride, cage, true, terms);
    let origins = averages.origins;
    let correlators = |values: [Vec<f64>; 3], cage_relative: bool| {
        values.map(|v| correlator_of(lags, frame_interval, v, origins.clone(), cage_relative))
    };
    let [overlap, scattering, msd] = correlators(averages.plain, false);
    let cage_relative = cage.map(|_| correlators(averages.caged, true));
    Ok(RelaxationFunctions {
        overlap,
        scattering,
        msd,
        cage_relative,
    })
}

/// The most lags per decade [`log_spaced_lags`] spaces (callers refuse
/// more): at this density every lag up to about 430 is taken already, and
/// the whole range of a `usize` needs under 20,000 lags.
pub const MAX_LAGS_PER_DECADE: usize = 1000;

/// Lags roughly evenly spaced in `log t`: `round(10^(j / per_decade))` for
/// `j = 0, 1, ...`, duplicates removed, up to `max_lag`, and `max_lag`
/// itself appended when the sequence does not hit it; starts at 1, strictly
/// increasing, empty for `max_lag = 0`. `per_decade = 0` is taken as 1, and
/// more than [`MAX_LAGS_PER_DECADE`] as that many. The work is in
/// proportion to the lags returned: runs of `j` that round to one lag are
/// skipped (counting them one by one, 10^9 per decade never ended).
pub fn log_spaced_lags(max_lag: usize, per_decade: usize) -> Vec<usize> {
    let per_decade = per_decade.clamp(1, MAX_LAGS_PER_DECADE) as f64;
    let mut lags: Vec<usize> = Vec::new();
    if max_lag == 0 {
        return lags;
    }
    let mut j = 0u64;
    loop {
        let lag = 10f64.powf(j as f64 / per_decade).round();
        if lag > max_lag as f64 {
            break;
        }
        let lag = lag as usize;
        if lags.last() != Some(&lag) {
            lags.push(lag);
        }
        // The first j that can round above `lag`: 10^(j / per_decade) >=
        // lag + 1/2. Never less than j + 1, whatever the rounding of log10.
        let next = (per_decade * (lag as f64 + 0.5).log10()).floor() as u64;
        j = next.max(j + 1);
    }
    if lags.last() != Some(&max_lag) {
        lags.push(max_lag);
    }
    lags
}

/// Relaxation time: the first time the correlator falls to `threshold` or
/// below (paper Fig. "StrDyn"(c): `Q(tau_alpha) = 1/e`, so use
/// `threshold = exp(-1)`), interpolated linearly in `log t` between the
/// bracketing lags `t1 < t2` (`values(t1) > threshold >= values(t2)`):
/// `ln tau = ln t1 + (v1 - threshold)/(v1 - v2) (ln t2 - ln t1)`; linearly
/// in `t` when `t1 = 0`. Assumes increasing lags. `None` if it never falls
/// to the threshold or already is at or below it at the first lag (faster
/// than the sampling).
pub fn relaxation_time(correlator: &Correlator, threshold: f64) -> Option<f64> {
    let v = &correlator.values;
    let t = &correlator.lag_times;
    let i = v.iter().position(|&x| x <= threshold)?;
    if i == 0 || i >= t.len() {
        return None;
    }
    let (t1, t2, v1, v2) = (t[i - 1], t[i], v[i - 1], v[i]);
    if v1.is_nan() || v1 <= threshold || t2.is_nan() || t2 <= t1 {
        return None;
    }
    let frac = (v1 - threshold) / (v1 - v2);
    if t1 > 0.0 {
        Some((t1.ln() + frac * (t2.ln() - t1.ln())).exp())
    } else {
        Some(t1 + frac * (t2 - t1))
    }
}
