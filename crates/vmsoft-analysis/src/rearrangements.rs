//! Rearrangements: which cells take part in T1 events and when (paper
//! Sec. II, physics.md sec. 4), and the hop indicator `P_h(i; t)` used as the
//! event label in the fluid regime (paper Sec. IV, Eq. for `P_h`).
//!
//! The engine logs every Delaunay edge flip exactly, at every step, so T1
//! participation is read from the log rather than inferred from saved frames.
//! Time windows are half-open, `[from, to)`, throughout.

use rayon::prelude::*;

use crate::error::invalid;
use crate::AnalysisError;

/// A Delaunay edge as its ordered cell pair.
type Edge = (i32, i32);

/// Keep-mask of a T1 log after removing flip-backs, and how many were removed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FlipBackFilter {
    /// `kept[e]` is false for the events removed as flip-back pairs.
    pub kept: Vec<bool>,
    /// Number of flip-back pairs found (each removes two events).
    pub flip_backs: usize,
}

/// Drop rapid flip-backs from a T1 log: an event that loses edge `k-l` and
/// regains edge `i-j` less than `min_lifetime` after an earlier (kept) event
/// lost `i-j` and gained `k-l` undoes that event; both are dropped, so the
/// edge `k-l` that lived less than `min_lifetime` never counts as a T1.
///
/// `times[e]` and `cells[e] = [i, j, k, l]` (edge `i-j` lost, `k-l` gained)
/// come from the trajectory's `/t1` group, in logged order (non-decreasing
/// time). Entries with a `-1` (an unpaired change, only in tiny systems)
/// are never paired. `min_lifetime = 0` keeps everything.
pub fn filter_flip_backs(
    times: &[f64],
    cells: &[[i32; 4]],
    min_lifetime: f64,
) -> Result<FlipBackFilter, AnalysisError> {
    if times.len() != cells.len() {
        return Err(invalid(format!(
            "T1 log: {} times but {} cell quadruples",
            times.len(),
            cells.len()
        )));
    }
    if !(min_lifetime >= 0.0 && min_lifetime.is_finite()) {
        return Err(invalid(format!(
            "min_lifetime must be finite and >= 0, got {min_lifetime}"
        )));
    }
    let mut kept = vec![true; times.len()];
    let mut flip_backs = 0;
    if min_lifetime == 0.0 {
        return Ok(FlipBackFilter { kept, flip_backs });
    }
    let edge = |a: i32, b: i32| (a.min(b), a.max(b));
    // Kept events whose gained edge still exists, by (lost, gained) edge,
    // and the same events by their gained edge: an edge is gained only
    // while absent, so at most one open event gains a given edge.
    let mut open: std::collections::HashMap<(Edge, Edge), usize> = std::collections::HashMap::new();
    let mut by_gained: std::collections::HashMap<Edge, Edge> = std::collections::HashMap::new();
    // For an open event that destroyed the edge another open event had
    // created: that other event, revived if this one turns out a flip-back.
    let mut shadowed: std::collections::HashMap<usize, ((Edge, Edge), usize)> =
        std::collections::HashMap::new();
    for (e, c) in cells.iter().enumerate() {
        if c.contains(&-1) {
            continue;
        }
        let lost = edge(c[0], c[1]);
        let gained = edge(c[2], c[3]);
        if let Some(&earlier) = open.get(&(gained, lost)) {
            if times[e] - times[earlier] < min_lifetime {
                kept[earlier] = false;
                kept[e] = false;
                flip_backs += 1;
                open.remove(&(gained, lost));
                by_gained.remove(&gained);
                // With the pair gone, the edge it destroyed lives on.
                if let Some((key, event)) = shadowed.remove(&earlier) {
                    open.insert(key, event);
                    by_gained.insert(key.1, key.0);
                }
                continue;
            }
        }
        // The edge this event destroys ends the life of whatever event
        // created it: a later reversal of that event is no flip-back.
        if let Some(other_lost) = by_gained.remove(&lost) {
            if let Some(other) = open.remove(&(other_lost, lost)) {
                shadowed.insert(e, ((other_lost, lost), other));
            }
        }
        open.insert((lost, gained), e);
        by_gained.insert(gained, lost);
    }
    Ok(FlipBackFilter { kept, flip_backs })
}

/// For every cell, the sorted times of the T1 events it takes part in (the
/// four cells of each event: the two that lose their shared edge and the two
/// that gain one), stored as compressed rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Participation {
    /// Number of cells.
    pub n_cells: usize,
    /// Row starts, `n_cells + 1` entries.
    pub start: Vec<usize>,
    /// Event times, sorted within each cell's row.
    pub times: Vec<f64>,
}

impl Participation {
    /// Collect participation times from a T1 log (`times`, `cells` as in
    /// [`filter_flip_backs`]), keeping only the events with `kept[e]` when
    /// given. A cell listed twice in one event counts once.
    pub fn from_events(
        n_cells: usize,
        times: &[f64],
        cells: &[[i32; 4]],
        kept: Option<&[bool]>,
    ) -> Result<Self, AnalysisError> {
        if times.len() != cells.len() || kept.is_some_and(|k| k.len() != times.len()) {
            return Err(invalid(
                "T1 log: times, cells and keep-mask lengths differ".to_string(),
            ));
        }
        let mut counts = vec![0usize; n_cells + 1];
        let event_cells = |e: usize| {
            let c = cells[e];
            let mut out = [-1i32; 4];
            let mut m = 0;
            for &x in &c {
                if x >= 0 && !out[..m].contains(&x) {
                    out[m] = x;
                    m += 1;
                }
            }
            (out, m)
        };
        for (e, (&t, c)) in times.iter().zip(cells).enumerate() {
            if !t.is_finite() {
                return Err(invalid(format!("T1 log: event {e} has time {t}")));
            }
            // Windows are found by bisection over the times.
            if e > 0 && t < times[e - 1] {
                return Err(invalid(format!(
                    "T1 log: event {e} at time {t} comes before event {} at {}: events must \
                     be in the order they were logged",
                    e - 1,
                    times[e - 1]
                )));
            }
            if let Some(&bad) = c.iter().find(|&&x| x < -1 || x >= n_cells as i32) {
                return Err(invalid(format!(
                    "T1 log: event {e} names cell {bad}, but the run has {n_cells} cells"
                )));
            }
            if kept.is_some_and(|k| !k[e]) {
                continue;
            }
            let (list, m) = event_cells(e);
            for &x in &list[..m] {
                counts[x as usize + 1] += 1;
            }
        }
        for i in 0..n_cells {
            counts[i + 1] += counts[i];
        }
        let start = counts;
        let mut fill = start.clone();
        let mut out = vec![0.0; start[n_cells]];
        for (e, &t) in times.iter().enumerate() {
            if kept.is_some_and(|k| !k[e]) {
                continue;
            }
            let (list, m) = event_cells(e);
            for &x in &list[..m] {
                out[fill[x as usize]] = t;
                fill[x as usize] += 1;
            }
        }
        for i in 0..n_cells {
            out[start[i]..start[i + 1]].sort_by(f64::total_cmp);
        }
        Ok(Self {
            n_cells,
            start,
            times: out,
        })
    }

    /// The sorted event times of cell `i`.
    pub fn times_of(&self, i: usize) -> &[f64] {
        &self.times[self.start[i]..self.start[i + 1]]
    }

    /// Number of events of cell `i` with `from <= time < to`.
    pub fn count_in(&self, i: usize, from: f64, to: f64) -> usize {
        let t = self.times_of(i);
        let a = t.partition_point(|&x| x < from);
        let b = t.partition_point(|&x| x < to);
        b.saturating_sub(a)
    }

    /// Whether cell `i` takes part in an event with `from <= time < to`.
    pub fn any_in(&self, i: usize, from: f64, to: f64) -> bool {
        self.count_in(i, from, to) > 0
    }

    /// Per-cell flags: does the cell rearrange in `[t + window.0, t + window.1)`?
    pub fn rearranging_at(&self, t: f64, window: (f64, f64)) -> Vec<bool> {
        (0..self.n_cells)
            .map(|i| self.any_in(i, t + window.0, t + window.1))
            .collect()
    }

    /// Total number of (cell, event) participations.
    pub fn participations(&self) -> usize {
        self.times.len()
    }
}

/// The rearrangement rate `<P_R>`: the fraction of (cell, time origin) pairs
/// in which the cell takes part in a T1 during `[t + window.0, t + window.1)`,
/// over the origins `t` of `origins` whose window lies inside `coverage`
/// (the time span the T1 log covers). Returns `(rate, origins used)`.
pub fn mean_rearrangement_rate(
    participation: &Participation,
    origins: &[f64],
    window: (f64, f64),
    coverage: (f64, f64),
) -> (Option<f64>, usize) {
    let usable: Vec<f64> = origins
        .iter()
        .copied()
        .filter(|&t| window_inside(t, window, coverage))
        .collect();
    if usable.is_empty() || participation.n_cells == 0 {
        return (None, 0);
    }
    let hits: usize = usable
        .iter()
        .map(|&t| {
            participation
                .rearranging_at(t, window)
                .iter()
                .filter(|&&r| r)
                .count()
        })
        .sum();
    (
        Some(hits as f64 / (usable.len() * participation.n_cells) as f64),
        usable.len(),
    )
}

/// Whether `[t + window.0, t + window.1)` lies inside `coverage`, allowing
/// a relative rounding slack of `1e-9` of the window width on frame times.
pub fn window_inside(t: f64, window: (f64, f64), coverage: (f64, f64)) -> bool {
    let slack = 1e-9 * (window.1 - window.0).abs().max(1.0);
    t + window.0 >= coverage.0 - slack && t + window.1 <= coverage.1 + slack
}

/// The hop indicator on the frames where both of its windows are complete.
#[derive(Debug, Clone, PartialEq)]
pub struct HopIndicator {
    /// Frame indices (into the input) at which `P_h` is defined.
    pub frames: Vec<usize>,
    /// Number of cells.
    pub n_cells: usize,
    /// `P_h(i; t)` row-major: `values[k * n_cells + i]` at frame `frames[k]`.
    pub values: Vec<f64>,
}

impl HopIndicator {
    /// The values at the `k`-th defined frame.
    pub fn row(&self, k: usize) -> &[f64] {
        &self.values[k * self.n_cells..(k + 1) * self.n_cells]
    }
}

/// Refuse positions that are not finite, naming the first: a NaN would
/// turn its cell's results into NaN, or (through a comparison) into a
/// value that looks valid.
pub(crate) fn check_finite_frames(
    what: &str,
    frames: &[Vec<[f64; 2]>],
) -> Result<(), AnalysisError> {
    for (f, frame) in frames.iter().enumerate() {
        if let Some(i) = frame
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(invalid(format!(
                "{what}: cell {i} of frame {f} is at ({}, {}): positions must be finite",
                frame[i][0], frame[i][1]
            )));
        }
    }
    Ok(())
}

/// Hop indicator (Candelier, Dauchot & Biroli 2009; the paper's Sec. IV):
///
/// `P_h(i; t) = sqrt( <(r_i - <r_i>_B)^2>_A  <(r_i - <r_i>_A)^2>_B )`,
///
/// with `A = [t - w, t]`, `B = [t, t + w]` (both closed, so the frame at `t`
/// is in both), averages over the frames in each window, on *unwrapped*
/// positions `unwrapped[f][i]` at `times[f]`. Defined at frames whose two
/// windows lie inside the recorded span; `w` must cover at least one frame
/// interval on each side.
pub fn hop_indicator(
    unwrapped: &[Vec<[f64; 2]>],
    times: &[f64],
    w: f64,
) -> Result<HopIndicator, AnalysisError> {
    if unwrapped.len() != times.len() {
        return Err(invalid(format!(
            "hop indicator: {} frames but {} times",
            unwrapped.len(),
            times.len()
        )));
    }
    if !(w > 0.0 && w.is_finite()) {
        return Err(invalid(format!(
            "hop indicator: window must be > 0, got {w}"
        )));
    }
    if times
        .windows(2)
        .any(|p| p[1].partial_cmp(&p[0]) != Some(std::cmp::Ordering::Greater))
    {
        return Err(invalid(
            "hop indicator: frame times must increase strictly".to_string(),
        ));
    }
    let n = unwrapped.first().map_or(0, Vec::len);
    if unwrapped.iter().any(|f| f.len() != n) {
        return Err(invalid(
            "hop indicator: frames have different numbers of cells".to_string(),
        ));
    }
    check_finite_frames("hop indicator", unwrapped)?;
    let slack = 1e-9 * w;
    let (t_first, t_last) = match (times.first(), times.last()) {
        (Some(&a), Some(&b)) => (a, b),
        _ => {
            return Err(invalid("hop indicator: no frames".to_string()));
        }
    };
    let frames: Vec<usize> = (0..times.len())
        .filter(|&f| times[f] - w >= t_first - slack && times[f] + w <= t_last + slack)
        .collect();
    if frames.is_empty() {
        return Err(invalid(format!(
            "hop indicator: the run spans {} time units, shorter than the two windows (2 w = {})",
            t_last - t_first,
            2.0 * w
        )));
    }
    let interval = times.windows(2).map(|p| p[1] - p[0]).fold(0.0, f64::max);
    if w < interval * (1.0 - 1e-9) {
        return Err(invalid(format!(
            "hop indicator: window {w} is shorter than the largest frame interval {interval}: \
             each window must hold frames besides t itself"
        )));
    }
    let mut values = vec![0.0; frames.len() * n];
    values
        .par_chunks_mut(n.max(1))
        .zip(frames.par_iter())
        .for_each(|(row, &f)| {
            let t = times[f];
            let a_begin = times.partition_point(|&x| x < t - w - slack);
            let b_end = times.partition_point(|&x| x <= t + w + slack);
            let window_a = a_begin..f + 1;
            let window_b = f..b_end;
            for (i, out) in row.iter_mut().enumerate() {
                // Positions relative to r_i(t) keep the sums well conditioned
                // for cells that have wandered many box lengths.
                let origin = unwrapped[f][i];
                let rel = |g: usize| {
                    let r = unwrapped[g][i];
                    [r[0] - origin[0], r[1] - origin[1]]
                };
                let mean = |range: std::ops::Range<usize>| {
                    let m = range.len() as f64;
                    let mut s = [0.0; 2];
                    for g in range {
                        let r = rel(g);
                        s[0] += r[0];
                        s[1] += r[1];
                    }
                    [s[0] / m, s[1] / m]
                };
                let spread = |range: std::ops::Range<usize>, about: [f64; 2]| {
                    let m = range.len() as f64;
                    let mut s = 0.0;
                    for g in range {
                        let r = rel(g);
                        s += (r[0] - about[0]).powi(2) + (r[1] - about[1]).powi(2);
                    }
                    s / m
                };
                let mean_a = mean(window_a.clone());
                let mean_b = mean(window_b.clone());
                *out = (spread(window_a.clone(), mean_b) * spread(window_b.clone(), mean_a)).sqrt();
            }
        });
    Ok(HopIndicator {
        frames,
        n_cells: n,
        values,
    })
}

/// Unwrapped positions `r + image * L` from wrapped positions and image counters.
pub fn unwrap_positions(
    positions: &[[f64; 2]],
    images: &[[i32; 2]],
    box_size: [f64; 2],
) -> Vec<[f64; 2]> {
    positions
        .iter()
        .zip(images)
        .map(|(r, m)| {
            [
                r[0] + m[0] as f64 * box_size[0],
                r[1] + m[1] as f64 * box_size[1],
            ]
        })
        .collect()
}
