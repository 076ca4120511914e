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
    parallel, DisjointSlices, PeriodicTriangulation, VoronoiGeometry, PARALLEL_GRAIN,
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
    /// Cell geometry of the last evaluation.
    pub geometry: VoronoiGeometry,
    cell_energy: Vec<f64>,
    vertex_gradient: Vec<[f64; 2]>,
    corner_gradient: Vec<[[f64; 2]; 3]>,
}

impl VoronoiModel {
    /// Energy and forces `F_i = -dE/dr_i` of the current triangulation;
    /// `forces` must have one entry per cell. Returns the energy.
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
        ws.geometry.compute(tri);
        let geometry = &ws.geometry;
        let fans = tri.fans();
        let slots = fans.corners.len();
        let nt = tri.triangles().len();
        ws.cell_energy.resize(n, 0.0);
        ws.vertex_gradient.resize(slots, [0.0; 2]);
        ws.corner_gradient.resize(nt, [[0.0; 2]; 3]);

        // Per cell: the energy, and dE/dh at every vertex of its polygon:
        // dA/dh_s = (y_+ - y_-, x_- - x_+)/2 and
        // dP/dh_s = unit(h_s - h_-) + unit(h_s - h_+) = units[s-1] - units[s].
        {
            let (w, units) = (&geometry.vertices, &geometry.edge_units);
            let gradient = DisjointSlices::new(&mut ws.vertex_gradient);
            let model = self;
            let kernel = |(i, e): (usize, &mut f64)| {
                let (begin, end) = (fans.start[i] as usize, fans.start[i + 1] as usize);
                let da = geometry.areas[i] - model.a0[i];
                let dp = geometry.perimeters[i] - model.p0[i];
                *e = 0.5 * (model.ka * da * da + model.kp * dp * dp);
                let (ca, cp) = (0.5 * model.ka * da, model.kp * dp);
                // SAFETY: cells own disjoint slot ranges.
                let g = unsafe { gradient.range(begin, end) };
                let (w, units) = (&w[begin..end], &units[begin..end]);
                let m = w.len();
                for s in 0..m {
                    let before = if s == 0 { m - 1 } else { s - 1 };
                    let after = if s + 1 == m { 0 } else { s + 1 };
                    let (prev, next) = (w[before], w[after]);
                    g[s] = [
                        ca * (next[1] - prev[1]) + cp * (units[before][0] - units[s][0]),
                        ca * (prev[0] - next[0]) + cp * (units[before][1] - units[s][1]),
                    ];
                }
            };
            if parallel(n) {
                ws.cell_energy
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(PARALLEL_GRAIN / 8)
                    .for_each(kernel);
            } else {
                ws.cell_energy.iter_mut().enumerate().for_each(kernel);
            }
        }
        // Summed in cell order: the same total whatever the thread count.
        let energy: f64 = ws.cell_energy.iter().sum();

        // Through the circumcentre Jacobians onto the three corners of each triangle.
        {
            let vertex_gradient = &ws.vertex_gradient;
            let kernel = |(t, out): (usize, &mut [[f64; 2]; 3])| {
                let slot = fans.slot_of_corner[t];
                let g0 = vertex_gradient[slot[0] as usize];
                let g1 = vertex_gradient[slot[1] as usize];
                let g2 = vertex_gradient[slot[2] as usize];
                let g = [g0[0] + g1[0] + g2[0], g0[1] + g1[1] + g2[1]];
                let [b, c] = geometry.edge_vectors[t];
                let u = geometry.circumcentres[t];
                let (grad_b, grad_c) = circumcentre_pullback(b, c, u, g);
                *out = [
                    [g[0] - grad_b[0] - grad_c[0], g[1] - grad_b[1] - grad_c[1]],
                    grad_b,
                    grad_c,
                ];
            };
            if parallel(nt) {
                ws.corner_gradient
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(PARALLEL_GRAIN)
                    .for_each(kernel);
            } else {
                ws.corner_gradient.iter_mut().enumerate().for_each(kernel);
            }
        }

        // Gather per cell in fan order: the same sums whatever the thread count.
        {
            let corner_gradient = &ws.corner_gradient;
            let kernel = |(i, f): (usize, &mut [f64; 2])| {
                let (begin, end) = (fans.start[i] as usize, fans.start[i + 1] as usize);
                let mut sum = [0.0, 0.0];
                for &packed in &fans.corners[begin..end] {
                    let (t, k) = PeriodicTriangulation::unpack_corner(packed);
                    let g = corner_gradient[t][k];
                    sum[0] -= g[0];
                    sum[1] -= g[1];
                }
                *f = sum;
            };
            if parallel(n) {
                forces
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(PARALLEL_GRAIN / 8)
                    .for_each(kernel);
            } else {
                forces.iter_mut().enumerate().for_each(kernel);
            }
        }
        Ok(energy)
    }
}

/// `(du/db)^T g` and `(du/dc)^T g` for the circumcentre `u` of `(0, b, c)`.
#[inline]
pub fn circumcentre_pullback(
    b: [f64; 2],
    c: [f64; 2],
    u: [f64; 2],
    g: [f64; 2],
) -> ([f64; 2], [f64; 2]) {
    let bb = b[0] * b[0] + b[1] * b[1];
    let cc = c[0] * c[0] + c[1] * c[1];
    let inv_d = 0.5 / (b[0] * c[1] - b[1] * c[0]);
    let gu = g[0] * u[0] + g[1] * u[1];
    // d(N)/d(b_x) = (2 b_x c_y, cc - 2 b_x c_x), d(D)/d(b_x) = 2 c_y, etc.
    let grad_b = [
        (g[0] * 2.0 * b[0] * c[1] + g[1] * (cc - 2.0 * b[0] * c[0]) - gu * 2.0 * c[1]) * inv_d,
        (g[0] * (2.0 * b[1] * c[1] - cc) - g[1] * 2.0 * b[1] * c[0] + gu * 2.0 * c[0]) * inv_d,
    ];
    let grad_c = [
        (-g[0] * 2.0 * c[0] * b[1] + g[1] * (2.0 * c[0] * b[0] - bb) + gu * 2.0 * b[1]) * inv_d,
        (g[0] * (bb - 2.0 * c[1] * b[1]) + g[1] * 2.0 * c[1] * b[0] - gu * 2.0 * b[0]) * inv_d,
    ];
    (grad_b, grad_c)
}
