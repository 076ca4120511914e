//! The Voronoi-model energy and its analytic forces.
//!
//! `E = sum_i [kA/2 (A_i - A0_i)^2 + kP/2 (P_i - P0_i)^2]` (paper, Methods).
//! cellGPU implements the same energy without the factors 1/2, so its forces
//! are twice ours at equal parameters: its `KA = KP = 1` equals our
//! `ka = kp = 2`.
//!
//! Forces follow the chain rule through the Voronoi vertices (physics.md sec. 2):
//! `dE/dr_m = sum_t (dE/dh_t) . (dh_t/dr_m)` over the triangles `t` with a corner
//! at cell `m`, where `h_t` is the circumcentre of `t`. For a vertex `h_s` of cell
//! `i` with polygon neighbours `h_-` and `h_+` (counter-clockwise),
//! `dA_i/dh_s = 1/2 (y_+ - y_-, x_- - x_+)` and
//! `dP_i/dh_s = (h_s - h_-)/|h_s - h_-| + (h_s - h_+)/|h_s - h_+|`; a zero-length
//! edge contributes its subgradient 0. With corners 1 and 2 of `t` at `b` and `c`
//! relative to corner 0, `u = (c_y |b|^2 - b_y |c|^2, b_x |c|^2 - c_x |b|^2) / D`,
//! `D = 2 (b_x c_y - b_y c_x)`, and the Jacobians `du/db`, `du/dc` follow by the
//! quotient rule; corner 0 gets `I - du/db - du/dc` (translation invariance).

use rayon::prelude::*;
use vmsoft_geometry::{
    parallel, prefetch, prefetch_pays, DisjointSlices, PeriodicTriangulation, PARALLEL_GRAIN,
};

use crate::DynamicsError;

/// Parameters of the Voronoi energy, per cell.
///
/// Defaults `kA = kP = 1`, `A0 = 1`; the target perimeter is `P0 = p0 sqrt(A0)`
/// from the target shape index `p0`.
#[derive(Debug, Clone, PartialEq)]
pub struct VoronoiModel {
    /// Area stiffness `kA` (0 allowed: free particles when `kP = 0` too).
    pub ka: f64,
    /// Perimeter stiffness `kP`.
    pub kp: f64,
    /// Preferred area `A0_i` of every cell.
    pub a0: Vec<f64>,
    /// Preferred perimeter `P0_i` of every cell.
    pub p0: Vec<f64>,
}

impl VoronoiModel {
    /// A monodisperse model of `n` cells with target shape index `p0`.
    pub fn monodisperse(
        n: usize,
        shape_index: f64,
        a0: f64,
        ka: f64,
        kp: f64,
    ) -> Result<Self, DynamicsError> {
        Self::new(
            ka,
            kp,
            vec![a0; n],
            vec![shape_index * a0.max(0.0).sqrt(); n],
        )
    }

    /// A model with per-cell preferred areas and perimeters.
    pub fn new(ka: f64, kp: f64, a0: Vec<f64>, p0: Vec<f64>) -> Result<Self, DynamicsError> {
        let check = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(DynamicsError::Parameter(format!(
                    "{name} must be finite and >= 0, got {v}"
                )))
            }
        };
        check("ka", ka)?;
        check("kp", kp)?;
        if a0.len() != p0.len() {
            return Err(DynamicsError::Parameter(format!(
                "a0 has {} entries but p0 has {}",
                a0.len(),
                p0.len()
            )));
        }
        for (i, (&a, &p)) in a0.iter().zip(&p0).enumerate() {
            check(&format!("a0[{i}]"), a)?;
            check(&format!("p0[{i}] (target perimeter)"), p)?;
        }
        Ok(Self { ka, kp, a0, p0 })
    }

    /// Number of cells the parameters describe.
    pub fn n_cells(&self) -> usize {
        self.a0.len()
    }

    /// Energy from precomputed cell areas and perimeters.
    pub fn energy_of(&self, areas: &[f64], perimeters: &[f64]) -> f64 {
        let mut e = 0.0;
        for i in 0..areas.len() {
            let da = areas[i] - self.a0[i];
            let dp = perimeters[i] - self.p0[i];
            e += 0.5 * (self.ka * da * da + self.kp * dp * dp);
        }
        e
    }
}

/// Buffers for [`VoronoiModel::compute`], reused across time steps so the
/// step does not allocate.
#[derive(Debug, Clone, Default)]
pub struct ForceWorkspace {
    areas: Vec<f64>,
    perimeters: Vec<f64>,
    cell_energy: Vec<f64>,
    vertex_gradient: Vec<[f64; 2]>,
    corner_gradient: Vec<[[f64; 2]; 3]>,
}

impl ForceWorkspace {
    /// Cell areas `A_i` of the last evaluation.
    pub fn areas(&self) -> &[f64] {
        &self.areas
    }

    /// Cell perimeters `P_i` of the last evaluation.
    pub fn perimeters(&self) -> &[f64] {
        &self.perimeters
    }
}

impl VoronoiModel {
    /// Energy and forces `F_i = -dE/dr_i` of the current triangulation;
    /// `forces` must have one entry per cell. Returns the energy.
    ///
    /// Three passes over the circumcentres that the triangulation keeps
    /// ([`PeriodicTriangulation::circumcentre_frames`]), each a map (so the
    /// result is the same for any thread count): per cell, its polygon's area,
    /// perimeter, energy and `dE/dh` at each vertex; per triangle, the
    /// Jacobian pull-back onto its corners; then a gather per cell.
    pub fn compute(
        &self,
        tri: &PeriodicTriangulation,
        ws: &mut ForceWorkspace,
        forces: &mut [[f64; 2]],
    ) -> Result<f64, DynamicsError> {
        let n = tri.n_cells();
        if self.n_cells() != n || forces.len() != n {
            return Err(DynamicsError::Parameter(format!(
                "model has {} cells, triangulation {n}, force buffer {}",
                self.n_cells(),
                forces.len()
            )));
        }
        let fans = tri.fans();
        let slots = fans.corners.len();
        let nt = tri.triangles().len();
        ws.areas.resize(n, 0.0);
        ws.perimeters.resize(n, 0.0);
        ws.cell_energy.resize(n, 0.0);
        ws.vertex_gradient.resize(slots, [0.0; 2]);
        ws.corner_gradient.resize(nt, [[0.0; 2]; 3]);
        // All passes decide by the cell count: one thread or all for the
        // whole evaluation, never arrays handed between cores pass by pass.
        let threads = parallel(n);
        let prefetching = prefetch_pays(n);

        // Per cell, with w_s its polygon's vertices relative to its centre:
        // A = 1/2 sum w_s x w_{s+1}, P = sum |w_{s+1} - w_s|, and
        // dA/dh_s = (y_+ - y_-, x_- - x_+)/2,
        // dP/dh_s = unit(w_s - w_-) + unit(w_s - w_+) = units[s-1] - units[s].
        {
            let frames = tri.circumcentre_frames();
            let gradient = DisjointSlices::new(&mut ws.vertex_gradient);
            let areas = DisjointSlices::new(&mut ws.areas);
            let perimeters = DisjointSlices::new(&mut ws.perimeters);
            let model = self;
            let kernel = |(i, energy): (usize, &mut f64)| {
                if prefetching && i + PREFETCH_CELLS < n {
                    for &packed in &fans.corners[fans.row(i + PREFETCH_CELLS)] {
                        let (t, _) = PeriodicTriangulation::unpack_corner(packed);
                        prefetch(frames.as_ptr().wrapping_add(t));
                    }
                }
                let row = fans.row(i);
                let (begin, end) = (row.start, row.end);
                let corners = &fans.corners[begin..end];
                let vertex = |s: usize| {
                    let (t, k) = PeriodicTriangulation::unpack_corner(corners[s]);
                    frames[t].vertex_from[k]
                };
                // SAFETY: cells own disjoint slot ranges and one entry each.
                let (g, area, perimeter) = unsafe {
                    (
                        gradient.range(begin, end),
                        &mut areas.range(i, i + 1)[0],
                        &mut perimeters.range(i, i + 1)[0],
                    )
                };
                let cell = CellTargets {
                    a0: model.a0[i],
                    p0: model.p0[i],
                    ka: model.ka,
                    kp: model.kp,
                };
                let m = corners.len();
                *energy = if m <= LOCAL_POLYGON {
                    // Gathered once into a closed loop (`w[m] = w[0]`) on the
                    // stack: both passes over the polygon then read it there.
                    let mut w = [[0.0; 2]; LOCAL_POLYGON + 1];
                    for (s, slot) in w.iter_mut().enumerate().take(m) {
                        *slot = vertex(s);
                    }
                    w[m] = w[0];
                    polygon_gradient(m, |s| w[s], cell, g, area, perimeter)
                } else {
                    let closed = |s: usize| vertex(if s == m { 0 } else { s });
                    polygon_gradient(m, closed, cell, g, area, perimeter)
                };
            };
            for_each_indexed(&mut ws.cell_energy, threads, PARALLEL_GRAIN / 8, kernel);
        }
        // Summed in cell order: the same total whatever the thread count.
        let energy: f64 = ws.cell_energy.iter().sum();

        // Through the circumcentre Jacobians onto the three corners of each triangle.
        {
            let (vertex_gradient, frames) = (&ws.vertex_gradient, tri.circumcentre_frames());
            let kernel = |(t, out): (usize, &mut [[f64; 2]; 3])| {
                let ahead = fans.slot_of_corner.get(t + PREFETCH_TRIANGLES);
                if let Some(ahead) = ahead.filter(|_| prefetching) {
                    for &slot in ahead {
                        prefetch(vertex_gradient.as_ptr().wrapping_add(slot as usize));
                    }
                }
                let slot = fans.slot_of_corner[t];
                let g0 = vertex_gradient[slot[0] as usize];
                let g1 = vertex_gradient[slot[1] as usize];
                let g2 = vertex_gradient[slot[2] as usize];
                let g = [g0[0] + g1[0] + g2[0], g0[1] + g1[1] + g2[1]];
                let frame = &frames[t];
                let [u, from_b, from_c, _] = frame.vertex_from;
                let b = [u[0] - from_b[0], u[1] - from_b[1]];
                let c = [u[0] - from_c[0], u[1] - from_c[1]];
                let (grad_b, grad_c) =
                    circumcentre_pullback(b, c, u, frame.inverse_denominator(), g);
                *out = [
                    [g[0] - grad_b[0] - grad_c[0], g[1] - grad_b[1] - grad_c[1]],
                    grad_b,
                    grad_c,
                ];
            };
            for_each_indexed(&mut ws.corner_gradient, threads, PARALLEL_GRAIN, kernel);
        }

        // Gather per cell in fan order: the same sums whatever the thread count.
        {
            let corner_gradient = &ws.corner_gradient;
            let kernel = |(i, f): (usize, &mut [f64; 2])| {
                if prefetching && i + PREFETCH_CELLS < n {
                    for &packed in &fans.corners[fans.row(i + PREFETCH_CELLS)] {
                        let (t, _) = PeriodicTriangulation::unpack_corner(packed);
                        prefetch(corner_gradient.as_ptr().wrapping_add(t));
                    }
                }
                let row = fans.row(i);
                let (begin, end) = (row.start, row.end);
                let mut sum = [0.0, 0.0];
                for &packed in &fans.corners[begin..end] {
                    let (t, k) = PeriodicTriangulation::unpack_corner(packed);
                    let g = corner_gradient[t][k];
                    sum[0] -= g[0];
                    sum[1] -= g[1];
                }
                *f = sum;
            };
            for_each_indexed(forces, threads, PARALLEL_GRAIN / 8, kernel);
        }
        Ok(energy)
    }
}

/// Run `kernel` over `(index, &mut item)`, on rayon's pool in chunks of at
/// least `grain` items if `threads`.
pub(crate) fn for_each_indexed<T: Send, F: Fn((usize, &mut T)) + Sync + Send>(
    data: &mut [T],
    threads: bool,
    grain: usize,
    kernel: F,
) {
    if threads {
        data.par_iter_mut()
            .enumerate()
            .with_min_len(grain)
            .for_each(kernel);
    } else {
        data.iter_mut().enumerate().for_each(kernel);
    }
}

/// How far ahead (in cells) the per-cell passes prefetch the records they
/// will gather.
const PREFETCH_CELLS: usize = 8;

/// How far ahead (in triangles) the per-triangle pass prefetches.
const PREFETCH_TRIANGLES: usize = 16;

/// Polygons of up to this many vertices (all but pathological ones: the mean
/// is six) are gathered onto the stack once instead of read twice.
const LOCAL_POLYGON: usize = 15;

/// One cell's energy parameters.
#[derive(Clone, Copy)]
struct CellTargets {
    a0: f64,
    p0: f64,
    ka: f64,
    kp: f64,
}

/// Area, perimeter and energy of the polygon with vertices `vertex(0..m)`
/// (relative to the cell centre, counter-clockwise; `vertex(m)` must be
/// `vertex(0)`), and `dE/dh_s` into `g`:
/// `A = 1/2 sum w_s x w_{s+1}`, `P = sum |w_{s+1} - w_s|`,
/// `dA/dh_s = (y_+ - y_-, x_- - x_+)/2`,
/// `dP/dh_s = unit(w_s - w_-) + unit(w_s - w_+)`. The edge directions of the
/// first loop wait in `g` for the second, which overwrites them in order.
#[inline(always)]
fn polygon_gradient(
    m: usize,
    vertex: impl Fn(usize) -> [f64; 2],
    cell: CellTargets,
    g: &mut [[f64; 2]],
    area: &mut f64,
    perimeter: &mut f64,
) -> f64 {
    let g = &mut g[..m];
    let (mut twice_area, mut length) = (0.0, 0.0);
    let first = vertex(0);
    let mut w = first;
    for (s, unit) in g.iter_mut().enumerate() {
        let next = vertex(s + 1);
        twice_area += w[0] * next[1] - w[1] * next[0];
        let d = [next[0] - w[0], next[1] - w[1]];
        let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
        length += l;
        // A zero-length edge contributes its subgradient 0.
        let inv = if l > 0.0 { 1.0 / l } else { 0.0 };
        *unit = [d[0] * inv, d[1] * inv];
        w = next;
    }
    *area = 0.5 * twice_area;
    *perimeter = length;
    let da = *area - cell.a0;
    let dp = length - cell.p0;
    let (ca, cp) = (0.5 * cell.ka * da, cell.kp * dp);
    // Rolling window: `before` = w_{s-1}, `here` = w_s.
    let (mut before, mut here) = (vertex(m - 1), first);
    let mut unit_before = g[m - 1];
    for s in 0..m {
        let after = vertex(s + 1);
        let unit_here = g[s];
        g[s] = [
            ca * (after[1] - before[1]) + cp * (unit_before[0] - unit_here[0]),
            ca * (before[0] - after[0]) + cp * (unit_before[1] - unit_here[1]),
        ];
        before = here;
        here = after;
        unit_before = unit_here;
    }
    0.5 * (cell.ka * da * da + cell.kp * dp * dp)
}

/// `(du/db)^T g` and `(du/dc)^T g` for the circumcentre `u = N / D` of
/// `(0, b, c)`, given `1/D` (`D = 2 (b_x c_y - b_y c_x)`, see the module
/// docs for `N`).
///
/// By the quotient rule, `du/db_x = (dN/db_x - u dD/db_x) / D`, and so on;
/// contracted with `g` and collected, with `q_c = g x c = g_x c_y - g_y c_x`,
/// `q_b = g x b` and `gu = g . u`:
/// `g . du/db = (2 (b_x q_c - gu c_y) + g_y |c|^2, 2 (b_y q_c + gu c_x) - g_x |c|^2) / D`,
/// `g . du/dc = (-2 (c_x q_b - gu b_y) - g_y |b|^2, -2 (c_y q_b + gu b_x) + g_x |b|^2) / D`.
#[inline]
pub fn circumcentre_pullback(
    b: [f64; 2],
    c: [f64; 2],
    u: [f64; 2],
    inverse_denominator: f64,
    g: [f64; 2],
) -> ([f64; 2], [f64; 2]) {
    let bb = b[0] * b[0] + b[1] * b[1];
    let cc = c[0] * c[0] + c[1] * c[1];
    // Everything linear in g is scaled by 1/D once, up front.
    let gs = [g[0] * inverse_denominator, g[1] * inverse_denominator];
    let gu = gs[0] * u[0] + gs[1] * u[1];
    let qc = gs[0] * c[1] - gs[1] * c[0];
    let qb = gs[0] * b[1] - gs[1] * b[0];
    let grad_b = [
        2.0 * (b[0] * qc - gu * c[1]) + gs[1] * cc,
        2.0 * (b[1] * qc + gu * c[0]) - gs[0] * cc,
    ];
    let grad_c = [
        -2.0 * (c[0] * qb - gu * b[1]) - gs[1] * bb,
        -2.0 * (c[1] * qb + gu * b[0]) + gs[0] * bb,
    ];
    (grad_b, grad_c)
}
