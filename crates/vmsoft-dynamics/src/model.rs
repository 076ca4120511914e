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

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;
use vmsoft_geometry::kernel::{parallel, DisjointSlices, PARALLEL_GRAIN};
use vmsoft_geometry::{
    wide_lanes, CellFans, CircumcentreFrame, FanSlots, FanSlotsMut, KernelBuild,
    PeriodicTriangulation,
};

use crate::DynamicsError;

/// Parameters of the Voronoi energy, per cell.
///
/// The type has no defaults: [`VoronoiModel::new`] and
/// [`VoronoiModel::monodisperse`] take every value (the defaults `kA = kP = 1`,
/// `A0 = 1` belong to scenes and to the Python `VoronoiModel`). Unlike there,
/// where `p0` is the target shape index, the field `p0` here holds target
/// perimeters `P0_i = p0_i sqrt(A0_i)`.
#[derive(Debug, Clone, PartialEq)]
pub struct VoronoiModel {
    /// Area stiffness `kA` (0 allowed: free particles when `kP = 0` too).
    pub ka: f64,
    /// Perimeter stiffness `kP`.
    pub kp: f64,
    /// Preferred area `A0_i` of every cell.
    pub a0: Vec<f64>,
    /// Target perimeter `P0_i` of every cell (a length, `p0_i sqrt(A0_i)`;
    /// not the shape index `p0_i`).
    pub p0: Vec<f64>,
}

impl VoronoiModel {
    /// A monodisperse model of `n` cells with target shape index
    /// `shape_index`, preferred area `a0` and stiffnesses `ka`, `kp`; each
    /// cell's target perimeter is `shape_index sqrt(a0)`.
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

    /// A model with stiffnesses `ka`, `kp` and, per cell, preferred areas `a0`
    /// (`A0_i`) and target perimeters `p0` (`P0_i`, lengths: pass
    /// `p0_i sqrt(A0_i)` for a shape index `p0_i`). Every value must be finite
    /// and >= 0, and `a0` and `p0` of the same length.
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

    /// The energy of the last evaluation, `E = sum_i E_i`, summed in cell
    /// order (the value [`VoronoiModel::compute`] returns, bit for bit):
    /// on demand, since a time step that records no energy needs no sum,
    /// a serial chain of `N` additions (about 1% of a step at N = 1024).
    pub fn energy(&self) -> f64 {
        self.cell_energy.iter().sum()
    }
}

/// The force `F_i = -dE/dr_i` on cell `i` after [`VoronoiModel::corner_forces`]
/// on the triangulation whose fan slots are `slots`
/// ([`PeriodicTriangulation::fan_slots`], which then hold the corner
/// contributions): minus the sum of its row, in fan order (the value
/// [`VoronoiModel::gather_bounded`] gathers, bit for bit, whatever the
/// thread count).
#[inline(always)]
pub fn force_on(slots: FanSlots<'_>, i: usize) -> [f64; 2] {
    let mut sum = [0.0, 0.0];
    for g in slots.row(i) {
        sum[0] -= g[0];
        sum[1] -= g[1];
    }
    sum
}

impl VoronoiModel {
    /// Energy and forces `F_i = -dE/dr_i` of the current triangulation;
    /// `forces` must have one entry per cell. Returns the energy.
    ///
    /// Three passes, each a map (so the result is the same for any thread
    /// count): per cell, from the Voronoi vertices that the triangulation
    /// keeps per fan slot ([`PeriodicTriangulation::fan_vertices`]), its
    /// polygon's area, perimeter, energy and `dE/dh` at each vertex, written
    /// over the vertices; per triangle, from its corner coordinates, the
    /// Jacobian pull-back onto its corners, written over their slots; then
    /// per cell the sum of its row of slots. The fan slots hold those
    /// corner forces afterwards, until the next update writes the vertices
    /// again.
    pub fn compute(
        &self,
        tri: &mut PeriodicTriangulation,
        ws: &mut ForceWorkspace,
        forces: &mut [[f64; 2]],
    ) -> Result<f64, DynamicsError> {
        Ok(self.compute_bounded(tri, ws, forces, None)?.0)
    }

    /// [`Self::compute`], and with `bound = Some((scale, limit))` also
    /// whether some cell's force fails `|scale F_x| <= limit` and
    /// `|scale F_y| <= limit` (a non-finite force fails it too), tested as
    /// the forces are gathered, so that a caller's drift check needs no
    /// pass of its own.
    pub fn compute_bounded(
        &self,
        tri: &mut PeriodicTriangulation,
        ws: &mut ForceWorkspace,
        forces: &mut [[f64; 2]],
        bound: Option<(f64, f64)>,
    ) -> Result<(f64, bool), DynamicsError> {
        let beyond = self.forces_bounded(tri, ws, forces, bound)?;
        Ok((ws.energy(), beyond))
    }

    /// [`Self::compute_bounded`] without the energy's sum, which
    /// [`ForceWorkspace::energy`] gives when it is wanted:
    /// [`Self::corner_forces`], then [`Self::gather_bounded`].
    pub fn forces_bounded(
        &self,
        tri: &mut PeriodicTriangulation,
        ws: &mut ForceWorkspace,
        forces: &mut [[f64; 2]],
        bound: Option<(f64, f64)>,
    ) -> Result<bool, DynamicsError> {
        if forces.len() != tri.n_cells() {
            return Err(DynamicsError::Parameter(format!(
                "triangulation has {} cells, force buffer {}",
                tri.n_cells(),
                forces.len()
            )));
        }
        self.corner_forces(tri, ws)?;
        Ok(Self::gather_bounded(tri, forces, bound))
    }

    /// The first two passes of [`Self::compute`]: every cell's area,
    /// perimeter and energy into `ws`, and in the fan slots of `tri`
    /// ([`PeriodicTriangulation::fan_vertices_to_overwrite`]) the force that
    /// each corner of every triangle exerts on its cell. The forces
    /// themselves are the sums per cell, [`force_on`], which a time step
    /// forms as it uses them ([`crate::Simulation::advance`]) and
    /// [`Self::gather_bounded`] forms for every cell.
    pub fn corner_forces(
        &self,
        tri: &mut PeriodicTriangulation,
        ws: &mut ForceWorkspace,
    ) -> Result<(), DynamicsError> {
        let n = tri.n_cells();
        if self.n_cells() != n {
            return Err(DynamicsError::Parameter(format!(
                "model has {} cells, triangulation {n}",
                self.n_cells(),
            )));
        }
        let nt = tri.triangles().len();
        ws.areas.resize(n, 0.0);
        ws.perimeters.resize(n, 0.0);
        ws.cell_energy.resize(n, 0.0);
        let FanSlotsMut {
            fans,
            values,
            coords,
        } = tri.fan_vertices_to_overwrite();
        // All passes decide by the cell count: one thread or all for the
        // whole evaluation, never arrays handed between cores pass by pass.
        let threads = parallel(n);

        // Per cell, with w_s its polygon's vertices relative to its centre:
        // A = 1/2 sum w_s x w_{s+1}, P = sum |w_{s+1} - w_s|, and
        // dA/dh_s = (y_+ - y_-, x_- - x_+)/2,
        // dP/dh_s = unit(w_s - w_-) + unit(w_s - w_+) = units[s-1] - units[s].
        {
            let pass = PolygonPass {
                fans,
                slots: DisjointSlices::new(values),
                areas: DisjointSlices::new(&mut ws.areas),
                perimeters: DisjointSlices::new(&mut ws.perimeters),
                model: self,
            };
            let build = KernelBuild::detect();
            for_each_chunk(
                &mut ws.cell_energy,
                threads,
                POLYGON_CHUNK,
                |start, chunk| pass.run(start, chunk, build),
            );
        }
        // Each cell's energy stays in `ws.cell_energy`, summed in cell order
        // on demand: the same total whatever the thread count.

        // Through the circumcentre Jacobians onto the three corners of each
        // triangle, in place: each corner's result replaces its slot's dE/dh.
        {
            let pass = PullbackPass {
                slot_of_corner: &fans.slot_of_corner,
                slot_values: DisjointSlices::new(values),
                coords,
            };
            let wide = wide_lanes();
            let chunk = |c: usize| {
                let start = c * PULLBACK_CHUNK;
                pass.run(start, (start + PULLBACK_CHUNK).min(nt), wide);
            };
            let chunks = nt.div_ceil(PULLBACK_CHUNK);
            if threads {
                (0..chunks).into_par_iter().for_each(chunk);
            } else {
                pass.run(0, nt, wide);
            }
        }

        Ok(())
    }

    /// The forces on every cell after [`Self::corner_forces`] on `tri` into
    /// `forces` (one per cell), gathered per cell in fan order
    /// ([`force_on`]). With `bound = Some((scale, limit))`, also whether
    /// some cell's force fails `|scale F_x| <= limit` and `|scale F_y| <=
    /// limit` (a non-finite force fails it too).
    pub fn gather_bounded(
        tri: &PeriodicTriangulation,
        forces: &mut [[f64; 2]],
        bound: Option<(f64, f64)>,
    ) -> bool {
        let slots = tri.fan_slots();
        let beyond = AtomicBool::new(false);
        let kernel = |(i, f): (usize, &mut [f64; 2])| {
            let sum = force_on(slots, i);
            *f = sum;
            if bound.is_some_and(|bound| exceeds(sum, bound)) {
                beyond.store(true, Ordering::Relaxed);
            }
        };
        let threads = parallel(forces.len());
        for_each_indexed(forces, threads, PARALLEL_GRAIN / 8, kernel);
        beyond.into_inner()
    }
}

/// Whether `f` fails `|scale f_x| <= limit` and `|scale f_y| <= limit`
/// (a non-finite `f` fails it): the drift bound of a time step.
#[inline(always)]
pub(crate) fn exceeds(f: [f64; 2], (scale, limit): (f64, f64)) -> bool {
    !((scale * f[0]).abs() <= limit && (scale * f[1]).abs() <= limit)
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

/// Run `kernel(start, &mut data[start..start + k])` over chunks of `chunk`
/// items (one chunk, the whole of `data`, unless `threads`), on rayon's
/// pool if `threads`.
fn for_each_chunk<T: Send, F: Fn(usize, &mut [T]) + Sync + Send>(
    data: &mut [T],
    threads: bool,
    chunk: usize,
    kernel: F,
) {
    if threads {
        data.par_chunks_mut(chunk)
            .enumerate()
            .for_each(|(c, items)| kernel(c * chunk, items));
    } else {
        kernel(0, data);
    }
}

/// Cells per task of the parallel polygon pass.
const POLYGON_CHUNK: usize = 128;

/// The first force pass: per cell, its polygon's area, perimeter, energy and
/// `dE/dh` at each vertex, written over the vertex in its fan slot.
struct PolygonPass<'a> {
    fans: &'a CellFans,
    /// Per fan slot: its Voronoi vertex, then `dE/dh` there.
    slots: DisjointSlices<'a, [f64; 2]>,
    areas: DisjointSlices<'a, f64>,
    perimeters: DisjointSlices<'a, f64>,
    model: &'a VoronoiModel,
}

/// The `WIDTH` parameter of [`PolygonPass::cell`]: lanes per register of
/// the build that runs (2 is the portable one).
const PORTABLE_WIDTH: usize = 2;

impl PolygonPass<'_> {
    /// Cells `start..start + energies.len()`, each writing its energy, with
    /// the kernel `build` (the same operations in the same order in every
    /// build, so the same bits: the builds differ only in how many lanes a
    /// register holds).
    fn run(&self, start: usize, energies: &mut [f64], build: KernelBuild) {
        #[cfg(target_arch = "x86_64")]
        match build {
            // SAFETY: `detect` chose these builds after checking the CPU.
            KernelBuild::Avx512 => return unsafe { self.cells_avx512(start, energies) },
            KernelBuild::Avx2 => return unsafe { self.cells_avx2(start, energies) },
            KernelBuild::Portable => {}
        }
        let _ = build;
        self.cells::<PORTABLE_WIDTH>(start, energies);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn cells_avx2(&self, start: usize, energies: &mut [f64]) {
        self.cells::<4>(start, energies);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2")]
    fn cells_avx512(&self, start: usize, energies: &mut [f64]) {
        self.cells::<8>(start, energies);
    }

    #[inline(always)]
    fn cells<const WIDTH: usize>(&self, start: usize, energies: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if WIDTH == 4 {
            // SAFETY: only `cells_avx2` runs with width 4.
            return unsafe { self.cells_in_pairs(start, energies) };
        }
        for (j, energy) in energies.iter_mut().enumerate() {
            *energy = self.cell::<WIDTH>(start + j);
        }
    }

    /// The four-lane build, two cells at a time ([`wide::polygon_gradients`]).
    #[cfg(target_arch = "x86_64")]
    #[inline]
    #[target_feature(enable = "avx2")]
    fn cells_in_pairs(&self, start: usize, energies: &mut [f64]) {
        let mut pairs = energies.chunks_exact_mut(2);
        let mut i = start;
        for pair in &mut pairs {
            // The polygons' borrows of their slots end with this block, before
            // `cell` borrows them again.
            let together = match [self.wide_polygon(i), self.wide_polygon(i + 1)] {
                [Some(a), Some(b)] => Some(wide::polygon_gradients([a, b])),
                _ => None,
            };
            if let Some(energy) = together {
                pair.copy_from_slice(&energy);
            } else {
                pair[0] = self.cell::<4>(i);
                pair[1] = self.cell::<4>(i + 1);
            }
            i += 2;
        }
        for energy in pairs.into_remainder() {
            *energy = self.cell::<4>(i);
        }
    }

    /// Cell `i`'s polygon for the four-lane kernel, unless it has more than
    /// eight vertices (or, against the fans' invariant, a row of fewer
    /// than eight slots).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn wide_polygon(&self, i: usize) -> Option<wide::Polygon<'_>> {
        let fans = self.fans;
        let row = fans.row(i);
        let (begin, m) = (row.start, row.len());
        if m > LANES || (fans.capacity[i] as usize) < LANES {
            return None;
        }
        // SAFETY: cells own disjoint slot ranges, of `capacity` (here at
        // least eight) slots within the fans' (validated), and one entry each.
        let (slots, area, perimeter) = unsafe {
            (
                self.slots.range_unchecked(begin, begin + LANES),
                self.areas.item_unchecked(i),
                self.perimeters.item_unchecked(i),
            )
        };
        Some(wide::Polygon {
            m,
            slots: slots.try_into().unwrap(),
            cell: self.targets(i),
            area,
            perimeter,
        })
    }

    /// Cell `i`'s energy parameters.
    #[inline(always)]
    fn targets(&self, i: usize) -> CellTargets {
        let model = self.model;
        CellTargets {
            a0: model.a0[i],
            p0: model.p0[i],
            ka: model.ka,
            kp: model.kp,
        }
    }

    #[inline(always)]
    fn cell<const WIDTH: usize>(&self, i: usize) -> f64 {
        // Every build reads the fans' slots row after row, which the
        // hardware prefetches.
        let fans = self.fans;
        let row = fans.row(i);
        let (begin, end) = (row.start, row.end);
        let m = row.len();
        // The wide kernels store whole groups of eight slots, so they get
        // every slot the row owns ([`CellFans::MIN_CAPACITY`] or more).
        let owned = begin + fans.capacity[i] as usize;
        // SAFETY: cells own disjoint slot ranges within the fans'
        // (validated), and one entry each.
        let (row_slots, area, perimeter) = unsafe {
            (
                self.slots.range_unchecked(begin, owned.max(end)),
                self.areas.item_unchecked(i),
                self.perimeters.item_unchecked(i),
            )
        };
        let cell = self.targets(i);
        if m <= LANES {
            #[cfg(target_arch = "x86_64")]
            match WIDTH {
                // SAFETY: only `cells_avx512` runs with width 8.
                8 => {
                    return unsafe {
                        wide::polygon_gradient_avx512(m, row_slots, cell, area, perimeter)
                    }
                }
                // SAFETY: only `cells_avx2` runs with width 4.
                4 => {
                    return unsafe { wide::polygon_gradient(m, row_slots, cell, area, perimeter) };
                }
                _ => {}
            }
            polygon_gradient_lanes(m, row_slots, cell, area, perimeter)
        } else {
            polygon_gradient(m, row_slots, cell, area, perimeter)
        }
    }
}

/// Triangles per task of the parallel pull-back pass (a multiple of four).
const PULLBACK_CHUNK: usize = 512;

/// The second force pass: per triangle, `dE/dh` summed over its three cells'
/// polygons and pulled back through the circumcentre Jacobians onto its
/// corners ([`circumcentre_pullback`]), each corner's result written over
/// its fan slot's `dE/dh`.
struct PullbackPass<'a> {
    slot_of_corner: &'a [[u32; 3]],
    /// Read and written only at the slots of each triangle's own corners:
    /// `slot_of_corner` is one to one, so no two triangles touch a slot.
    slot_values: DisjointSlices<'a, [f64; 2]>,
    /// Each triangle's corner coordinates, from which its circumcentre is
    /// recomputed ([`CircumcentreFrame::from_corners`], the same bits as the
    /// sweep's): cheaper than storing 64 bytes per triangle in the sweep and
    /// reading them back here, at every size measured.
    coords: &'a [[[f64; 2]; 3]],
}

impl PullbackPass<'_> {
    /// Triangles `start..end`; with `wide`, four at a time in AVX2 (the
    /// same operations, so the same bits).
    fn run(&self, start: usize, end: usize, wide: bool) {
        #[cfg(target_arch = "x86_64")]
        if wide {
            // SAFETY: `wide` comes from `wide_lanes`, which checked for AVX2.
            unsafe { self.triangles_avx2(start, end) };
            return;
        }
        let _ = wide;
        for t in start..end {
            self.store(t, self.triangle(t));
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn triangles_avx2(&self, start: usize, end: usize) {
        // No software prefetch of the slots: with triangles numbered along
        // the cells' curve, their slots lie in rows that the polygon pass
        // has just written nearby, and prefetching them cost 28
        // instructions per cell-step from 8192 cells with no time to show
        // for it, on one thread or two (docs/benchmarks.md, session 14).
        let mut t = start;
        while t + 4 <= end {
            wide::pullback_four(self, t);
            t += 4;
        }
        for t in t..end {
            self.store(t, self.triangle(t));
        }
    }

    /// The value of fan slot `slot`.
    ///
    /// # Safety
    /// Only for a slot of a corner of the triangle being computed (from
    /// `slot_of_corner`, whose entries are slots of the fans: the
    /// triangulation validates them), which no other task touches.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn slot(&self, slot: u32) -> &mut [f64; 2] {
        let slot = slot as usize;
        // SAFETY: the caller's contract.
        unsafe { self.slot_values.item_unchecked(slot) }
    }

    /// Write triangle `t`'s corner gradients over its slots' `dE/dh`.
    #[inline(always)]
    fn store(&self, t: usize, corners: [[f64; 2]; 3]) {
        for (&slot, value) in self.slot_of_corner[t].iter().zip(corners) {
            // SAFETY: `t`'s own slots.
            unsafe { *self.slot(slot) = value };
        }
    }

    /// The corner gradients `[I - du/db - du/dc, du/db, du/dc]^T g` of
    /// triangle `t`, `g` being the sum of its vertex's three `dE/dh` (read
    /// from its slots, so before [`Self::store`] overwrites them).
    #[inline(always)]
    fn triangle(&self, t: usize) -> [[f64; 2]; 3] {
        // SAFETY: `t`'s own slots.
        let [g0, g1, g2] = self.slot_of_corner[t].map(|slot| unsafe { *self.slot(slot) });
        let g = [g0[0] + g1[0] + g2[0], g0[1] + g1[1] + g2[1]];
        let frame = CircumcentreFrame::from_corners(&self.coords[t]);
        let [u, from_b, from_c, _] = frame.vertex_from;
        let b = [u[0] - from_b[0], u[1] - from_b[1]];
        let c = [u[0] - from_c[0], u[1] - from_c[1]];
        let (grad_b, grad_c) = circumcentre_pullback(b, c, u, frame.inverse_denominator(), g);
        [
            [g[0] - grad_b[0] - grad_c[0], g[1] - grad_b[1] - grad_c[1]],
            grad_b,
            grad_c,
        ]
    }
}

/// Polygons of up to this many vertices (nearly every cell of a tissue:
/// the mean is six) take the fixed-width kernel [`polygon_gradient_lanes`].
const LANES: usize = 8;

/// `((v0 + v4) + (v2 + v6)) + ((v1 + v5) + (v3 + v7))`: a sum in a fixed
/// order that four-lane and two-lane registers both compute without
/// shuffling, so every build gets the same bits.
#[inline(always)]
fn lane_sum(v: &[f64; LANES]) -> f64 {
    ((v[0] + v[4]) + (v[2] + v[6])) + ((v[1] + v[5]) + (v[3] + v[7]))
}

/// For a polygon of `m` vertices (row `m - 1`), the vertex that each entry
/// of the padded ring of [`polygon_gradient_lanes`] holds: entry `e` is
/// vertex `(e + m - 1) mod m`, so entries `s`, `s + 1`, `s + 2` are vertex
/// `s`'s predecessor, itself and its successor (the AVX2 kernel loads all
/// twelve, three registers of four).
const RING: [[u8; LANES + 4]; LANES] = {
    let mut table = [[0u8; LANES + 4]; LANES];
    let mut m = 1;
    while m <= LANES {
        let mut e = 0;
        while e < LANES + 4 {
            table[m - 1][e] = ((e + m - 1) % m) as u8;
            e += 1;
        }
        m += 1;
    }
    table
};

/// [`polygon_gradient`] for `m <= LANES` vertices, one lane per vertex
/// (struct of arrays over fixed-width loops, so that the compiler computes
/// several edges per instruction, without branches). Lane `s` holds vertex
/// `s` and the edge that ends there; lanes `m..` repeat vertices and are
/// masked out of the sums. The area and perimeter are summed by
/// [`lane_sum`]. Only the first `m` slots of `row` are read and written.
#[inline(always)]
fn polygon_gradient_lanes(
    m: usize,
    row: &mut [[f64; 2]],
    cell: CellTargets,
    area: &mut f64,
    perimeter: &mut f64,
) -> f64 {
    assert!((1..=LANES).contains(&m) && row.len() >= m);
    let ring = &RING[m - 1][..LANES + 2];
    let (mut ring_x, mut ring_y) = ([0.0; LANES + 2], [0.0; LANES + 2]);
    for e in 0..LANES + 2 {
        [ring_x[e], ring_y[e]] = row[ring[e] as usize];
    }
    // Edge `s - 1 -> s` (the one ending at vertex s), its cross product,
    // length and direction.
    let (mut cross, mut length) = ([0.0; LANES], [0.0; LANES]);
    let (mut unit_x, mut unit_y) = ([0.0; LANES], [0.0; LANES]);
    for s in 0..LANES {
        let (x0, y0, x1, y1) = (ring_x[s], ring_y[s], ring_x[s + 1], ring_y[s + 1]);
        let d = [x1 - x0, y1 - y0];
        let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
        // A zero-length edge contributes its subgradient 0.
        let inv = if l > 0.0 { 1.0 / l } else { 0.0 };
        let live = s < m;
        cross[s] = if live { x0 * y1 - y0 * x1 } else { 0.0 };
        length[s] = if live { l } else { 0.0 };
        unit_x[s] = d[0] * inv;
        unit_y[s] = d[1] * inv;
    }
    *area = 0.5 * lane_sum(&cross);
    *perimeter = lane_sum(&length);
    let da = *area - cell.a0;
    let dp = *perimeter - cell.p0;
    let (ca, cp) = (0.5 * cell.ka * da, cell.kp * dp);
    // The edge leaving vertex s ends at vertex s + 1: lane s + 1, or lane 0
    // when s = 7 = m - 1 (for m < 8, lane m is the edge m - 1 -> 0 already).
    let (mut gx, mut gy) = ([0.0; LANES], [0.0; LANES]);
    for s in 0..LANES {
        let after = (s + 1) % LANES;
        gx[s] = ca * (ring_y[s + 2] - ring_y[s]) + cp * (unit_x[s] - unit_x[after]);
        gy[s] = ca * (ring_x[s] - ring_x[s + 2]) + cp * (unit_y[s] - unit_y[after]);
    }
    for (s, slot) in row[..m].iter_mut().enumerate() {
        *slot = [gx[s], gy[s]];
    }
    0.5 * (cell.ka * da * da + cell.kp * dp * dp)
}

/// The AVX2 builds of the polygon kernel ([`polygon_gradient_lanes`]) and
/// of the pull-back ([`PullbackPass::triangle`]): the same operations on the
/// same lanes in the same order (no fused multiply-add), four lanes per
/// register, so their results are bit for bit those of the portable kernels
/// (checked by `avx2_polygons_match_the_portable_kernel` and
/// `avx2_pullbacks_match_the_portable_kernel`).
#[cfg(target_arch = "x86_64")]
mod wide {
    use std::arch::x86_64::*;

    use vmsoft_geometry::lanes::avx2::{
        circumcentres, lanes_of, pair, store_records, Circumcentres,
    };
    use vmsoft_geometry::lanes::avx512;

    use super::{CellTargets, PullbackPass, LANES};

    /// `[a1, a2, a3, b0]`: the lanes one entry further along the ring.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn one_on(a: __m256d, b: __m256d) -> __m256d {
        _mm256_shuffle_pd::<0b0101>(a, two_on(a, b))
    }

    /// `[a2, a3, b0, b1]`: the lanes two entries further along the ring.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn two_on(a: __m256d, b: __m256d) -> __m256d {
        _mm256_permute2f128_pd::<0x21>(a, b)
    }

    /// [`super::lane_sum`] of lanes `lo = v0..v3`, `hi = v4..v7`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lane_sum(lo: __m256d, hi: __m256d) -> f64 {
        let s = _mm256_add_pd(lo, hi);
        let t = _mm_add_pd(_mm256_castpd256_pd128(s), _mm256_extractf128_pd::<1>(s));
        _mm_cvtsd_f64(_mm_add_sd(t, _mm_unpackhi_pd(t, t)))
    }

    /// `[p3, a0, a1, a2]`: the lanes one entry back along the ring, `p`
    /// being the register before `a`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn one_back(p: __m256d, a: __m256d) -> __m256d {
        _mm256_shuffle_pd::<0b0101>(_mm256_permute2f128_pd::<0x21>(p, a), a)
    }

    /// The x and y registers of a row's eight slots (vertex `s` in slot
    /// `s`); the lanes past the polygon's `m` vertices are stale (the
    /// padding lanes are filled in by [`polygon_gradient`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn row_lanes(v: &[[f64; 2]; LANES]) -> ([__m256d; 2], [__m256d; 2]) {
        let flat = v.as_flattened().as_ptr();
        // SAFETY: sixteen contiguous f64.
        let [a, b, c, d] = [0, 4, 8, 12].map(|k| unsafe { _mm256_loadu_pd(flat.add(k)) });
        // [x0 y0 x1 y1], [x2 y2 x3 y3] -> [x0 x2 x1 x3] -> [x0 x1 x2 x3]
        let order = |v: __m256d| _mm256_permute4x64_pd::<0b11_01_10_00>(v);
        (
            [
                order(_mm256_unpacklo_pd(a, b)),
                order(_mm256_unpacklo_pd(c, d)),
            ],
            [
                order(_mm256_unpackhi_pd(a, b)),
                order(_mm256_unpackhi_pd(c, d)),
            ],
        )
    }

    /// The polygon's vertices for the AVX-512 build: vertex `s` as register
    /// `s`; registers past the polygon repeat its last vertex. All eight
    /// are loaded whatever `m`, so no branch depends on it.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn vertex_pairs(vertices: &[[f64; 2]]) -> [__m128d; LANES] {
        let last = vertices.len() - 1;
        std::array::from_fn(|s| pair(&vertices[s.min(last)]))
    }

    /// Per vertex count `m` (row `m - 1`), all ones in the lanes from `m` on:
    /// those lanes of the `here` registers take vertex 0, so that lane `m`
    /// is the closing edge `m - 1 -> 0` again, as in the portable kernel.
    const PAST_THE_POLYGON: [[i64; LANES]; LANES] = {
        let mut table = [[0i64; LANES]; LANES];
        let mut m = 1;
        while m <= LANES {
            let mut s = m;
            while s < LANES {
                table[m - 1][s] = -1;
                s += 1;
            }
            m += 1;
        }
        table
    };

    /// One cell's polygon for [`polygon_gradients`]: `m` vertices, vertex
    /// `s` in slot `s` of the eight `slots`, its gradient to be written over
    /// them.
    pub(super) struct Polygon<'a> {
        pub(super) m: usize,
        pub(super) slots: &'a mut [[f64; 2]; LANES],
        pub(super) cell: CellTargets,
        pub(super) area: &'a mut f64,
        pub(super) perimeter: &'a mut f64,
    }

    /// [`polygon_gradients`] for one polygon given as a slice of eight or
    /// more slots; its energy.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) fn polygon_gradient(
        m: usize,
        row: &mut [[f64; 2]],
        cell: CellTargets,
        area: &mut f64,
        perimeter: &mut f64,
    ) -> f64 {
        let polygon = Polygon {
            m,
            slots: (&mut row[..LANES]).try_into().unwrap(),
            cell,
            area,
            perimeter,
        };
        polygon_gradients([polygon])[0]
    }

    /// [`super::polygon_gradient_lanes`] for `C` polygons at once, each read
    /// from a fan row's slots ([`vmsoft_geometry::PeriodicTriangulation::fan_vertices`])
    /// with contiguous loads, its gradient written over them; their
    /// energies. Each step is taken for all `C`
    /// before the next, so that the polygons' chains of dependent
    /// operations (through a square root and a division) overlap: one at a
    /// time, each cell waited on its own.
    ///
    /// All eight slots of each row are stored, the last `8 - m` with padding
    /// values, by plain stores (a fan row has at least eight,
    /// [`vmsoft_geometry::CellFans::MIN_CAPACITY`]): masked stores are slow
    /// on AMD CPUs, and no branch depends on `m` (the vertex counts of
    /// successive cells vary at random, and mispredicted branches held back
    /// the next cell's loads).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) fn polygon_gradients<const C: usize>(polygons: [Polygon<'_>; C]) -> [f64; C] {
        let m = polygons.each_ref().map(|p| {
            assert!((1..=LANES).contains(&p.m));
            p.m
        });
        let past = m.map(|m| {
            let past = &PAST_THE_POLYGON[m - 1];
            // SAFETY: eight contiguous i64.
            unsafe {
                [0, 4].map(|h| _mm256_castsi256_pd(_mm256_loadu_si256(past.as_ptr().add(h).cast())))
            }
        });
        // Lane s of each half: vertex s - 1, s and s + 1 around the polygon.
        let around = |c: usize, [lo, hi]: [__m256d; 2], coordinate: usize| {
            let vertices = &*polygons[c].slots;
            let first = _mm256_set1_pd(vertices[0][coordinate]);
            let last = _mm256_set1_pd(vertices[m[c] - 1][coordinate]);
            let here = [
                _mm256_blendv_pd(lo, first, past[c][0]),
                _mm256_blendv_pd(hi, first, past[c][1]),
            ];
            let before = [one_back(last, here[0]), one_back(here[0], here[1])];
            let after = [one_on(here[0], here[1]), one_on(here[1], first)];
            (before, here, after)
        };
        // Every vertex is read here, before any slot is written.
        let rows: [_; C] = std::array::from_fn(|c| row_lanes(polygons[c].slots));
        let xs: [_; C] = std::array::from_fn(|c| around(c, rows[c].0, 0));
        let ys: [_; C] = std::array::from_fn(|c| around(c, rows[c].1, 1));
        let pick = |c: usize, which: usize, h: usize| {
            let of = |v: &([__m256d; 2], [__m256d; 2], [__m256d; 2])| match which {
                0 => v.0[h],
                1 => v.1[h],
                _ => v.2[h],
            };
            (of(&xs[c]), of(&ys[c]))
        };
        let (zero, one) = (_mm256_setzero_pd(), _mm256_set1_pd(1.0));
        let lanes = [
            _mm256_set_pd(3.0, 2.0, 1.0, 0.0),
            _mm256_set_pd(7.0, 6.0, 5.0, 4.0),
        ];
        let mut cross = [[zero; 2]; C];
        let mut length = [[zero; 2]; C];
        let mut unit = [[(zero, zero); 2]; C];
        for h in 0..2 {
            for c in 0..C {
                let ((x0, y0), (x1, y1)) = (pick(c, 0, h), pick(c, 1, h));
                let (dx, dy) = (_mm256_sub_pd(x1, x0), _mm256_sub_pd(y1, y0));
                let l = _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)));
                let positive = _mm256_cmp_pd::<_CMP_GT_OQ>(l, zero);
                let inv = _mm256_and_pd(positive, _mm256_div_pd(one, l));
                let live = _mm256_cmp_pd::<_CMP_LT_OQ>(lanes[h], _mm256_set1_pd(m[c] as f64));
                let cr = _mm256_sub_pd(_mm256_mul_pd(x0, y1), _mm256_mul_pd(y0, x1));
                cross[c][h] = _mm256_and_pd(live, cr);
                length[c][h] = _mm256_and_pd(live, l);
                unit[c][h] = (_mm256_mul_pd(dx, inv), _mm256_mul_pd(dy, inv));
            }
        }
        let mut energies = [0.0; C];
        let mut coefficients = [(zero, zero); C];
        for c in 0..C {
            let area = 0.5 * lane_sum(cross[c][0], cross[c][1]);
            let perimeter = lane_sum(length[c][0], length[c][1]);
            let cell = polygons[c].cell;
            let da = area - cell.a0;
            let dp = perimeter - cell.p0;
            let (ca, cp) = (0.5 * cell.ka * da, cell.kp * dp);
            coefficients[c] = (_mm256_set1_pd(ca), _mm256_set1_pd(cp));
            energies[c] = 0.5 * (cell.ka * da * da + cell.kp * dp * dp);
            (cross[c][0], length[c][0]) = (_mm256_set1_pd(area), _mm256_set1_pd(perimeter));
        }
        for (c, polygon) in polygons.into_iter().enumerate() {
            *polygon.area = _mm256_cvtsd_f64(cross[c][0]);
            *polygon.perimeter = _mm256_cvtsd_f64(length[c][0]);
            let (ca, cp) = coefficients[c];
            let unit = unit[c];
            // The edge leaving vertex s: lane s + 1, wrapping from 7 to 0.
            let leaving = [
                (one_on(unit[0].0, unit[1].0), one_on(unit[0].1, unit[1].1)),
                (one_on(unit[1].0, unit[0].0), one_on(unit[1].1, unit[0].1)),
            ];
            let slots = polygon.slots.as_flattened_mut().as_mut_ptr();
            for h in 0..2 {
                let ((xb, yb), (xa, ya)) = (pick(c, 0, h), pick(c, 2, h));
                let gx = _mm256_add_pd(
                    _mm256_mul_pd(ca, _mm256_sub_pd(ya, yb)),
                    _mm256_mul_pd(cp, _mm256_sub_pd(unit[h].0, leaving[h].0)),
                );
                let gy = _mm256_add_pd(
                    _mm256_mul_pd(ca, _mm256_sub_pd(xb, xa)),
                    _mm256_mul_pd(cp, _mm256_sub_pd(unit[h].1, leaving[h].1)),
                );
                let (even, odd) = (_mm256_unpacklo_pd(gx, gy), _mm256_unpackhi_pd(gx, gy));
                // Slots 4h, 4h + 1, then 4h + 2, 4h + 3.
                let pairs = [
                    _mm256_permute2f128_pd::<0x20>(even, odd),
                    _mm256_permute2f128_pd::<0x31>(even, odd),
                ];
                for (pair, value) in pairs.into_iter().enumerate() {
                    // SAFETY: slots 4h + 2 pair and the next are below 8, in the row.
                    unsafe { _mm256_storeu_pd(slots.add(2 * (4 * h + 2 * pair)), value) };
                }
            }
        }
        energies
    }

    /// Per vertex count `m` (row `m - 1`), the lane indices of each lane's
    /// predecessor, itself and successor on the polygon, for the eight-lane
    /// build: lane `s` holds vertex `s mod m`, as entry `s + 1` of [`RING`]
    /// does, so the padding lanes repeat the four-lane build's.
    const AROUND: [[[i64; LANES]; 3]; LANES] = {
        let mut table = [[[0i64; LANES]; 3]; LANES];
        let mut m = 1;
        while m <= LANES {
            let mut s = 0;
            while s < LANES {
                table[m - 1][0][s] = ((s + m - 1) % m) as i64;
                table[m - 1][1][s] = (s % m) as i64;
                table[m - 1][2][s] = ((s + 1) % m) as i64;
                s += 1;
            }
            m += 1;
        }
        table
    };

    /// [`super::lane_sum`] of the eight lanes of `v`, in its order.
    #[inline]
    #[target_feature(enable = "avx512f,avx2")]
    fn lane_sum8(v: __m512d) -> f64 {
        let [lo, hi] = avx512::halves(v);
        lane_sum(lo, hi)
    }

    /// [`polygon_gradient`] with eight lanes per register: the whole polygon
    /// in one, so one square root and one division per cell. It reads the
    /// `m` vertices from the first slots of `row` and stores only those
    /// slots, with the gradient.
    #[inline]
    #[target_feature(enable = "avx512f,avx2")]
    pub(super) fn polygon_gradient_avx512(
        m: usize,
        row: &mut [[f64; 2]],
        cell: CellTargets,
        area: &mut f64,
        perimeter: &mut f64,
    ) -> f64 {
        assert!((1..=LANES).contains(&m) && row.len() >= m);
        let pairs = vertex_pairs(&row[..m]);
        let g = row;
        let (x, y) = avx512::lanes_of(pairs);
        // SAFETY: each row of the table is eight contiguous i64.
        let index = |k: usize| unsafe { _mm512_loadu_si512(AROUND[m - 1][k].as_ptr().cast()) };
        let (before, here, after) = (index(0), index(1), index(2));
        let (xb, yb) = (
            _mm512_permutexvar_pd(before, x),
            _mm512_permutexvar_pd(before, y),
        );
        let (xh, yh) = (
            _mm512_permutexvar_pd(here, x),
            _mm512_permutexvar_pd(here, y),
        );
        let (xa, ya) = (
            _mm512_permutexvar_pd(after, x),
            _mm512_permutexvar_pd(after, y),
        );
        let zero = _mm512_setzero_pd();
        let (dx, dy) = (_mm512_sub_pd(xh, xb), _mm512_sub_pd(yh, yb));
        let l = _mm512_sqrt_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)));
        let positive = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(l, zero);
        // Lanes that are not positive get +0, as the four-lane build's mask.
        let inv = _mm512_maskz_div_pd(positive, _mm512_set1_pd(1.0), l);
        let live = ((1u32 << m) - 1) as __mmask8;
        let c = _mm512_sub_pd(_mm512_mul_pd(xb, yh), _mm512_mul_pd(yb, xh));
        *area = 0.5 * lane_sum8(_mm512_maskz_mov_pd(live, c));
        *perimeter = lane_sum8(_mm512_maskz_mov_pd(live, l));
        let (ux, uy) = (_mm512_mul_pd(dx, inv), _mm512_mul_pd(dy, inv));
        let da = *area - cell.a0;
        let dp = *perimeter - cell.p0;
        let (ca, cp) = (0.5 * cell.ka * da, cell.kp * dp);
        let (ca, cp) = (_mm512_set1_pd(ca), _mm512_set1_pd(cp));
        // The edge leaving vertex s: lane s + 1, wrapping from 7 to 0.
        let next = _mm512_set_epi64(0, 7, 6, 5, 4, 3, 2, 1);
        let (lx, ly) = (
            _mm512_permutexvar_pd(next, ux),
            _mm512_permutexvar_pd(next, uy),
        );
        let gx = _mm512_add_pd(
            _mm512_mul_pd(ca, _mm512_sub_pd(ya, yb)),
            _mm512_mul_pd(cp, _mm512_sub_pd(ux, lx)),
        );
        let gy = _mm512_add_pd(
            _mm512_mul_pd(ca, _mm512_sub_pd(xb, xa)),
            _mm512_mul_pd(cp, _mm512_sub_pd(uy, ly)),
        );
        // Slots 0..4 and 4..8 as [gx gy] pairs; those from m on are masked
        // out of the stores (cheap with AVX-512's mask registers).
        let first = _mm512_permutex2var_pd(gx, _mm512_set_epi64(11, 3, 10, 2, 9, 1, 8, 0), gy);
        let second = _mm512_permutex2var_pd(gx, _mm512_set_epi64(15, 7, 14, 6, 13, 5, 12, 4), gy);
        let slots = g.as_mut_ptr().cast::<f64>();
        let doubles = 2 * m as u32;
        // SAFETY: the unmasked lanes are the 2m doubles of `g`; masked lanes
        // are neither read nor written.
        unsafe {
            _mm512_mask_storeu_pd(slots, ((1u32 << doubles.min(8)) - 1) as __mmask8, first);
            if m > 4 {
                let mask = ((1u32 << (doubles - 8)) - 1) as __mmask8;
                _mm512_mask_storeu_pd(slots.wrapping_add(8), mask, second);
            }
        }
        0.5 * (cell.ka * da * da + cell.kp * dp * dp)
    }

    /// [`super::PullbackPass::triangle`] for the four triangles `t..t + 4`,
    /// one per lane, into `out` (four entries).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) fn pullback_four(pass: &PullbackPass<'_>, t: usize) {
        let coords: &[[[f64; 2]; 3]; 4] = pass.coords[t..t + 4].try_into().unwrap();
        let slots: [[u32; 3]; 4] = pass.slot_of_corner[t..t + 4].try_into().unwrap();
        // SAFETY: the four triangles' own slots.
        let corner = |k: usize| lanes_of(slots.map(|s| pair(unsafe { pass.slot(s[k]) })));
        let ((g0x, g0y), (g1x, g1y), (g2x, g2y)) = (corner(0), corner(1), corner(2));
        let gx = _mm256_add_pd(_mm256_add_pd(g0x, g1x), g2x);
        let gy = _mm256_add_pd(_mm256_add_pd(g0y, g1y), g2y);
        let Circumcentres {
            b: (bx, by),
            e: (ex, ey),
            inv_d,
            u: (ux, uy),
            ..
        } = circumcentres(coords);
        let (sub, add, mul) = (_mm256_sub_pd, _mm256_add_pd, _mm256_mul_pd);
        // `b` and `c` as the portable kernel has them, from the frame's
        // `u - b` and `u - c` (`CircumcentreFrame::vertex_from`): rounded
        // twice, as when the frames were stored, so every run keeps its bits.
        let (bx, by) = (sub(ux, sub(ux, bx)), sub(uy, sub(uy, by)));
        let (cx, cy) = (sub(ux, sub(ux, ex)), sub(uy, sub(uy, ey)));
        // As in `circumcentre_pullback`, operation for operation.
        let bb = add(mul(bx, bx), mul(by, by));
        let cc = add(mul(cx, cx), mul(cy, cy));
        let (gsx, gsy) = (mul(gx, inv_d), mul(gy, inv_d));
        let gu = add(mul(gsx, ux), mul(gsy, uy));
        let qc = sub(mul(gsx, cy), mul(gsy, cx));
        let qb = sub(mul(gsx, by), mul(gsy, bx));
        let (two, minus_two) = (_mm256_set1_pd(2.0), _mm256_set1_pd(-2.0));
        let gbx = add(mul(two, sub(mul(bx, qc), mul(gu, cy))), mul(gsy, cc));
        let gby = sub(mul(two, add(mul(by, qc), mul(gu, cx))), mul(gsx, cc));
        let gcx = sub(mul(minus_two, sub(mul(cx, qb), mul(gu, by))), mul(gsy, bb));
        let gcy = add(mul(minus_two, add(mul(cy, qb), mul(gu, bx))), mul(gsx, bb));
        let g0x = sub(sub(gx, gbx), gcx);
        let g0y = sub(sub(gy, gby), gcy);
        let mut out = [[[0.0; 2]; 3]; 4];
        store_records(&mut out, [g0x, g0y, gbx, gby, gcx, gcy]);
        // Through the slots read above, not `store`'s second lookup.
        for (record, slots) in out.into_iter().zip(slots) {
            for (slot, value) in slots.into_iter().zip(record) {
                // SAFETY: the four triangles' own slots.
                unsafe { *pass.slot(slot) = value };
            }
        }
    }
}

/// One cell's energy parameters.
#[derive(Clone, Copy)]
struct CellTargets {
    a0: f64,
    p0: f64,
    ka: f64,
    kp: f64,
}

/// Area, perimeter and energy of the polygon whose vertices (relative to
/// the cell centre, counter-clockwise) are the first `m` slots of `row`,
/// and `dE/dh_s` written over vertex `s`:
/// `A = 1/2 sum w_s x w_{s+1}`, `P = sum |w_{s+1} - w_s|`,
/// `dA/dh_s = (y_+ - y_-, x_- - x_+)/2`,
/// `dP/dh_s = unit(w_s - w_-) + unit(w_s - w_+)`. The second loop keeps the
/// vertices it has overwritten (and the first) in a rolling window, and
/// forms each edge's direction again, with the first loop's operations.
#[inline(always)]
fn polygon_gradient(
    m: usize,
    row: &mut [[f64; 2]],
    cell: CellTargets,
    area: &mut f64,
    perimeter: &mut f64,
) -> f64 {
    let w = &mut row[..m];
    let edge = |a: [f64; 2], b: [f64; 2]| {
        let d = [b[0] - a[0], b[1] - a[1]];
        (d, (d[0] * d[0] + d[1] * d[1]).sqrt())
    };
    // A zero-length edge contributes its subgradient 0.
    let unit = |a: [f64; 2], b: [f64; 2]| {
        let (d, l) = edge(a, b);
        let inv = if l > 0.0 { 1.0 / l } else { 0.0 };
        [d[0] * inv, d[1] * inv]
    };
    let (first, last) = (w[0], w[m - 1]);
    let (mut twice_area, mut length) = (0.0, 0.0);
    for s in 0..m {
        let (here, next) = (w[s], if s + 1 == m { first } else { w[s + 1] });
        twice_area += here[0] * next[1] - here[1] * next[0];
        length += edge(here, next).1;
    }
    *area = 0.5 * twice_area;
    *perimeter = length;
    let da = *area - cell.a0;
    let dp = length - cell.p0;
    let (ca, cp) = (0.5 * cell.ka * da, cell.kp * dp);
    // Rolling window: `before` = w_{s-1}, `here` = w_s, read before slot s
    // is overwritten.
    let (mut before, mut here) = (last, first);
    let mut unit_before = unit(last, first);
    for s in 0..m {
        let after = if s + 1 == m { first } else { w[s + 1] };
        let unit_here = unit(here, after);
        w[s] = [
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

#[cfg(test)]
mod tests {
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};

    use super::*;

    /// Random polygons of 1 to 8 vertices, some with repeated vertices (zero
    /// edges).
    fn polygons() -> Vec<(Vec<[f64; 2]>, CellTargets)> {
        polygons_up_to(LANES)
    }

    /// Random polygons of 1 to `most` vertices, as [`polygons`].
    fn polygons_up_to(most: usize) -> Vec<(Vec<[f64; 2]>, CellTargets)> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut found = Vec::new();
        for trial in 0..4000 {
            let m = 1 + trial % most;
            let mut w: Vec<[f64; 2]> = (0..m)
                .map(|s| {
                    let angle = std::f64::consts::TAU * (s as f64 + rng.random::<f64>()) / m as f64;
                    let r = 0.3 + rng.random::<f64>();
                    [r * angle.cos(), r * angle.sin()]
                })
                .collect();
            if trial % 5 == 0 && m > 1 {
                let s = trial % m;
                w[s] = w[(s + 1) % m];
            }
            let cell = CellTargets {
                a0: 0.5 + rng.random::<f64>(),
                p0: 3.0 + rng.random::<f64>(),
                ka: rng.random::<f64>(),
                kp: rng.random::<f64>(),
            };
            found.push((w, cell));
        }
        found
    }

    fn lanes_kernel(w: &[[f64; 2]], cell: CellTargets) -> (Vec<[f64; 2]>, f64, f64, f64) {
        let (mut g, mut area, mut perimeter) = (w.to_vec(), 0.0, 0.0);
        let e = polygon_gradient_lanes(w.len(), &mut g, cell, &mut area, &mut perimeter);
        (g, area, perimeter, e)
    }

    fn sequential_kernel(w: &[[f64; 2]], cell: CellTargets) -> (Vec<[f64; 2]>, f64, f64, f64) {
        // Slots past the polygon, as a fan row has, which it must not touch.
        let mut row = w.to_vec();
        row.extend([[f64::NAN; 2]; 3]);
        let (mut area, mut perimeter) = (0.0, 0.0);
        let e = polygon_gradient(w.len(), &mut row, cell, &mut area, &mut perimeter);
        assert!(row[w.len()..]
            .iter()
            .all(|v| v[0].is_nan() && v[1].is_nan()));
        row.truncate(w.len());
        (row, area, perimeter, e)
    }

    /// The polygon's energy `kA/2 (A - A0)^2 + kP/2 (P - P0)^2`, from its
    /// vertices alone (the shoelace area and the summed edge lengths).
    fn polygon_energy(w: &[[f64; 2]], cell: CellTargets) -> f64 {
        let m = w.len();
        let (mut twice_area, mut perimeter) = (0.0, 0.0);
        for s in 0..m {
            let (a, b) = (w[s], w[(s + 1) % m]);
            twice_area += a[0] * b[1] - a[1] * b[0];
            perimeter += (b[0] - a[0]).hypot(b[1] - a[1]);
        }
        let (da, dp) = (0.5 * twice_area - cell.a0, perimeter - cell.p0);
        0.5 * (cell.ka * da * da + cell.kp * dp * dp)
    }

    #[test]
    fn the_in_place_polygon_gradient_is_the_energy_s_derivative() {
        // Up to 24 vertices: the in-place kernel of polygons beyond the
        // lanes, whose second loop keeps what it overwrote.
        let mut checked = 0;
        for (w, cell) in polygons_up_to(24) {
            let m = w.len();
            let (g, area, perimeter, e) = sequential_kernel(&w, cell);
            assert!((e - polygon_energy(&w, cell)).abs() <= 1e-13 * (1.0 + e.abs()));
            assert!(area.is_finite() && perimeter.is_finite());
            // A repeated vertex has no derivative (a zero edge): skip those.
            let repeated = (0..m).any(|s| w[s] == w[(s + 1) % m]);
            if repeated || m < 3 {
                continue;
            }
            let h = 1e-6;
            for s in 0..m {
                for axis in 0..2 {
                    let moved = |by: f64| {
                        let mut v = w.clone();
                        v[s][axis] += by;
                        polygon_energy(&v, cell)
                    };
                    let numeric = (moved(h) - moved(-h)) / (2.0 * h);
                    let scale = 1.0 + g[s][axis].abs();
                    assert!(
                        (g[s][axis] - numeric).abs() < 1e-6 * scale,
                        "m = {m}, vertex {s}, axis {axis}: {} vs {numeric}",
                        g[s][axis]
                    );
                }
            }
            checked += 1;
        }
        assert!(checked > 2000, "{checked} polygons checked");
    }

    #[test]
    fn the_lanes_kernel_agrees_with_the_sequential_one() {
        for (w, cell) in polygons() {
            let m = w.len();
            let (g, area, perimeter, e) = lanes_kernel(&w, cell);
            let (g_seq, area_seq, perimeter_seq, e_seq) = sequential_kernel(&w, cell);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * (1.0 + b.abs());
            assert!(close(area, area_seq) && close(perimeter, perimeter_seq) && close(e, e_seq));
            for (a, b) in g.iter().zip(&g_seq) {
                assert!(
                    close(a[0], b[0]) && close(a[1], b[1]),
                    "m = {m}: {a:?} vs {b:?}"
                );
            }
        }
    }

    /// A wide polygon kernel as the tests call it: the vertex count, the
    /// targets, the row of slots given (holding the vertices, to be
    /// overwritten with the gradient), then area and perimeter.
    #[cfg(target_arch = "x86_64")]
    type WideKernel<'a> =
        &'a dyn Fn(usize, CellTargets, &mut [[f64; 2]], &mut f64, &mut f64) -> f64;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_polygons_match_the_portable_kernel() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        let kernel = |m, cell, row: &mut [[f64; 2]], area: &mut _, perimeter: &mut _| {
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { wide::polygon_gradient(m, row, cell, area, perimeter) }
        };
        // The AVX2 build always stores a whole row of eight.
        wide_polygons_match_the_portable_kernel(&kernel, |_| vec![LANES]);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_polygons_in_pairs_match_single_ones() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        let padded = |w: &[[f64; 2]]| {
            let mut row = [[f64::NAN; 2]; LANES];
            row[..w.len()].copy_from_slice(w);
            row
        };
        let bits = |v: &[[f64; 2]; LANES], m: usize| {
            v[..m]
                .iter()
                .map(|p| p.map(f64::to_bits))
                .collect::<Vec<_>>()
        };
        let cases = polygons();
        // Neighbours in the list differ in vertex count: every pairing of counts.
        for pair in cases.windows(2) {
            let [(w0, cell0), (w1, cell1)] = pair else {
                unreachable!()
            };
            let rows = [padded(w0), padded(w1)];
            let (mut single, mut together) = (rows, rows);
            let (mut a, mut p) = ([0.0; 2], [0.0; 2]);
            let (mut a2, mut p2) = ([0.0; 2], [0.0; 2]);
            let cells = [*cell0, *cell1];
            let ms = [w0.len(), w1.len()];
            let mut e = [0.0; 2];
            for c in 0..2 {
                // SAFETY: the CPU has AVX2 (checked above).
                e[c] = unsafe {
                    wide::polygon_gradient(ms[c], &mut single[c], cells[c], &mut a[c], &mut p[c])
                };
            }
            let [g0, g1] = &mut together;
            let [area0, area1] = &mut a2;
            let [perimeter0, perimeter1] = &mut p2;
            let polygons = [
                wide::Polygon {
                    m: ms[0],
                    slots: g0,
                    cell: cells[0],
                    area: area0,
                    perimeter: perimeter0,
                },
                wide::Polygon {
                    m: ms[1],
                    slots: g1,
                    cell: cells[1],
                    area: area1,
                    perimeter: perimeter1,
                },
            ];
            // SAFETY: the CPU has AVX2 (checked above).
            let e2 = unsafe { wide::polygon_gradients(polygons) };
            assert_eq!(
                e.map(f64::to_bits),
                e2.map(f64::to_bits),
                "energies, m = {ms:?}"
            );
            assert_eq!(
                a.map(f64::to_bits),
                a2.map(f64::to_bits),
                "areas, m = {ms:?}"
            );
            assert_eq!(
                p.map(f64::to_bits),
                p2.map(f64::to_bits),
                "perimeters, m = {ms:?}"
            );
            for c in 0..2 {
                assert_eq!(
                    bits(&single[c], ms[c]),
                    bits(&together[c], ms[c]),
                    "m = {ms:?}"
                );
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx512_polygons_match_the_portable_kernel() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("no AVX-512 on this CPU: nothing to compare");
            return;
        }
        let kernel = |m, cell, row: &mut [[f64; 2]], area: &mut _, perimeter: &mut _| {
            // SAFETY: the CPU has AVX-512F (checked above).
            unsafe { wide::polygon_gradient_avx512(m, row, cell, area, perimeter) }
        };
        wide_polygons_match_the_portable_kernel(&kernel, |m| vec![m, m.max(LANES)]);
    }

    /// Bit-for-bit comparison of `kernel` (which the CPU must support) with
    /// [`polygon_gradient_lanes`], for each number of slots that `givens(m)`
    /// lists (vertex s in slot s, the slots past the polygon holding stale
    /// values, here NaN, as unused slots of a fan row do), and a check that
    /// it writes no slot past those.
    #[cfg(target_arch = "x86_64")]
    fn wide_polygons_match_the_portable_kernel(
        kernel: WideKernel<'_>,
        givens: impl Fn(usize) -> Vec<usize>,
    ) {
        let cases = polygons().into_iter().flat_map(|(w, cell)| {
            let m = w.len();
            givens(m)
                .into_iter()
                .map(move |given| (w.clone(), cell, given))
        });
        for (w, cell, given) in cases {
            let m = w.len();
            // The slots after those given belong to other cells: untouched.
            let sentinel = [f64::from_bits(0x7ff8_dead_beef_0000); 2];
            let mut padded = vec![sentinel; given + LANES];
            padded[..given].fill([f64::NAN; 2]);
            padded[..m].copy_from_slice(&w);
            let (mut area, mut perimeter) = (0.0, 0.0);
            let e = kernel(m, cell, &mut padded[..given], &mut area, &mut perimeter);
            let bits = |v: f64| v.to_bits();
            assert!(
                padded[given..]
                    .iter()
                    .all(|v| v.map(bits) == sentinel.map(bits)),
                "a slot past the {given} given was written, m = {m}"
            );
            let g = &padded[..m];
            let (g_lanes, area_lanes, perimeter_lanes, e_lanes) = lanes_kernel(&w, cell);
            assert_eq!(bits(area), bits(area_lanes), "area, m = {m}");
            assert_eq!(bits(perimeter), bits(perimeter_lanes), "perimeter, m = {m}");
            assert_eq!(bits(e), bits(e_lanes), "energy, m = {m}");
            for (a, b) in g.iter().zip(&g_lanes) {
                assert_eq!(a.map(bits), b.map(bits), "gradient, m = {m}");
            }
        }
    }

    #[test]
    fn avx2_pullbacks_match_the_portable_kernel() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        // Divided by 3 for full mantissas: sums of the raw draws (multiples
        // of 2^-51) would be exact in any order.
        let mut value = || (4.0 * rng.random::<f64>() - 2.0) / 3.0;
        // 4003 triangles: groups of four and a remainder of three.
        let coords: Vec<[[f64; 2]; 3]> = (0..4003)
            .map(|_| [[value(), value()], [value(), value()], [value(), value()]])
            .collect();
        // Corners in shuffled slots, one each, with unused slots between.
        let slots = 3 * coords.len() + 500;
        let vertex_gradient: Vec<[f64; 2]> = (0..slots).map(|_| [value(), value()]).collect();
        let mut order: Vec<u32> = (0..slots as u32).collect();
        order.shuffle(&mut rand::rngs::StdRng::seed_from_u64(13));
        let slot_of_corner: Vec<[u32; 3]> = order
            .chunks_exact(3)
            .take(coords.len())
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        // Each triangle's corner gradients from the untouched dE/dh.
        let expected: Vec<[[f64; 2]; 3]> = {
            let mut scratch = vertex_gradient.clone();
            let pass = PullbackPass {
                slot_of_corner: &slot_of_corner,
                slot_values: DisjointSlices::new(&mut scratch),
                coords: &coords,
            };
            (0..coords.len()).map(|t| pass.triangle(t)).collect()
        };
        let run = |wide: bool| {
            let mut values = vertex_gradient.clone();
            let pass = PullbackPass {
                slot_of_corner: &slot_of_corner,
                slot_values: DisjointSlices::new(&mut values),
                coords: &coords,
            };
            for start in (0..coords.len()).step_by(PULLBACK_CHUNK) {
                pass.run(start, (start + PULLBACK_CHUNK).min(coords.len()), wide);
            }
            values
        };
        let bits = |v: &[f64; 2]| v.map(f64::to_bits);
        let portable = run(false);
        for (t, record) in expected.iter().enumerate() {
            for (k, value) in record.iter().enumerate() {
                let slot = slot_of_corner[t][k] as usize;
                assert_eq!(
                    bits(&portable[slot]),
                    bits(value),
                    "triangle {t} corner {k}"
                );
            }
        }
        // Slots of no corner are left alone.
        let used: std::collections::BTreeSet<u32> =
            slot_of_corner.iter().flatten().copied().collect();
        for slot in (0..slots).filter(|&s| !used.contains(&(s as u32))) {
            assert_eq!(
                bits(&portable[slot]),
                bits(&vertex_gradient[slot]),
                "slot {slot}"
            );
        }
        if wide_lanes() {
            for (slot, (a, b)) in run(true).iter().zip(&portable).enumerate() {
                assert_eq!(bits(a), bits(b), "slot {slot}");
            }
        } else {
            eprintln!("AVX2 build not in use on this CPU: nothing to compare");
        }
    }
}
