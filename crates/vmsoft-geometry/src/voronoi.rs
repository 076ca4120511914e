//! Voronoi cells of a periodic triangulation: vertices (circumcentres),
//! polygons, areas, perimeters and edge lengths.
//!
//! All quantities are computed in local frames (a triangle's circumcentre
//! relative to its corner 0, a polygon vertex relative to its own cell), so
//! no coordinate of the size of the box enters a difference and no periodic
//! image is ever materialised.

use crate::triangulation::PeriodicTriangulation;
use crate::{GeometryError, PeriodicBox};
use rayon::prelude::*;

/// Circumcentre of the triangle `(0, b, c)`: `u = (c_y |b|^2 - b_y |c|^2,
/// b_x |c|^2 - c_x |b|^2) / (2 (b_x c_y - b_y c_x))`.
#[inline]
pub fn circumcentre_from_origin(b: [f64; 2], c: [f64; 2]) -> [f64; 2] {
    let bb = b[0] * b[0] + b[1] * b[1];
    let cc = c[0] * c[0] + c[1] * c[1];
    let inv_d = 0.5 / (b[0] * c[1] - b[1] * c[0]);
    [
        (c[1] * bb - b[1] * cc) * inv_d,
        (b[0] * cc - c[0] * bb) * inv_d,
    ]
}

/// Per-triangle circumcentres and per-cell polygon measures.
///
/// Cell `i`'s polygon has vertices `vertices[s]` for `s` in its fan
/// ([`crate::CellFans::row`]), counter-clockwise, relative to the
/// cell centre. Area `A_i = 1/2 sum_s w_s x w_{s+1}`; perimeter
/// `P_i = sum_s |w_{s+1} - w_s|`.
#[derive(Debug, Clone, Default)]
pub struct VoronoiGeometry {
    /// Per triangle: circumcentre relative to corner 0.
    pub circumcentres: Vec<[f64; 2]>,
    /// Per fan slot: the Voronoi vertex relative to that slot's cell centre.
    pub vertices: Vec<[f64; 2]>,
    /// Per fan slot: unit vector from this vertex to the next one of the same
    /// polygon (zero for a zero-length edge).
    pub edge_units: Vec<[f64; 2]>,
    /// Per fan slot: length of the Voronoi edge from this vertex to the next.
    pub edge_lengths: Vec<f64>,
    /// Cell areas.
    pub areas: Vec<f64>,
    /// Cell perimeters.
    pub perimeters: Vec<f64>,
}

impl VoronoiGeometry {
    /// Compute everything for `tri` (buffers are reused across calls).
    pub fn compute(&mut self, tri: &PeriodicTriangulation) {
        self.compute_circumcentres(tri);
        self.compute_cells(tri);
    }

    /// The circumcentre of every triangle, relative to its corner 0
    /// ([`PeriodicTriangulation::circumcentre_frame`]).
    pub fn compute_circumcentres(&mut self, tri: &PeriodicTriangulation) {
        self.circumcentres.clear();
        self.circumcentres
            .extend((0..tri.triangles().len()).map(|t| tri.circumcentre_frame(t).vertex_from[0]));
    }

    /// Polygon vertices, edge directions, areas and perimeters. Each pass is a map over slots or cells, so the result
    /// is the same for any number of threads.
    pub fn compute_cells(&mut self, tri: &PeriodicTriangulation) {
        let fans = tri.fans();
        let n = tri.n_cells();
        let slots = fans.corners.len();
        self.vertices.resize(slots, [0.0; 2]);
        self.edge_units.resize(slots, [0.0; 2]);
        self.edge_lengths.resize(slots, 0.0);
        self.areas.resize(n, 0.0);
        self.perimeters.resize(n, 0.0);
        let go_parallel = parallel(n);
        {
            // The fans keep each slot's vertex in step with every move, unless
            // a caller wrote over them; then each is formed from its frame,
            // with the same bits.
            let kept = tri.fan_vertices();
            let vertex = |(slot, w): (usize, &mut [f64; 2])| {
                let packed = fans.corners[slot];
                if packed != crate::CellFans::UNUSED {
                    *w = match kept {
                        Some(kept) => kept[slot],
                        None => {
                            let (t, k) = PeriodicTriangulation::unpack_corner(packed);
                            tri.circumcentre_frame(t).vertex_from[k]
                        }
                    };
                }
            };
            if go_parallel {
                self.vertices
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(PARALLEL_GRAIN)
                    .for_each(vertex);
            } else {
                self.vertices.iter_mut().enumerate().for_each(vertex);
            }
        }
        {
            // One pass per cell: edge directions and lengths of its polygon
            // (written to the cell's own slot range) and its area and perimeter.
            let w = &self.vertices;
            let units = DisjointSlices::new(&mut self.edge_units);
            let lengths = DisjointSlices::new(&mut self.edge_lengths);
            let cell = |(i, (area, perimeter)): (usize, (&mut f64, &mut f64))| {
                let row = fans.row(i);
                let (begin, end) = (row.start, row.end);
                // SAFETY: cells own disjoint slot ranges (their fan rows).
                let (units, lengths) =
                    unsafe { (units.range(begin, end), lengths.range(begin, end)) };
                let w = &w[begin..end];
                let m = w.len();
                let (mut twice_area, mut sum) = (0.0, 0.0);
                for s in 0..m {
                    let (p, q) = (w[s], w[if s + 1 == m { 0 } else { s + 1 }]);
                    twice_area += p[0] * q[1] - p[1] * q[0];
                    let d = [q[0] - p[0], q[1] - p[1]];
                    let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
                    sum += l;
                    lengths[s] = l;
                    units[s] = if l > 0.0 {
                        [d[0] / l, d[1] / l]
                    } else {
                        [0.0, 0.0]
                    };
                }
                *area = 0.5 * twice_area;
                *perimeter = sum;
            };
            if parallel(n) {
                self.areas
                    .par_iter_mut()
                    .zip(self.perimeters.par_iter_mut())
                    .enumerate()
                    .with_min_len(PARALLEL_GRAIN / 8)
                    .for_each(cell);
            } else {
                self.areas
                    .iter_mut()
                    .zip(self.perimeters.iter_mut())
                    .enumerate()
                    .for_each(cell);
            }
        }
    }
}

/// Shared mutable access to a slice for tasks that write disjoint ranges of
/// it (each cell writes only its own fan slots).
pub struct DisjointSlices<'a, T> {
    ptr: *mut T,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: access goes through `range`, whose callers guarantee disjointness.
unsafe impl<T: Send> Sync for DisjointSlices<'_, T> {}
unsafe impl<T: Send> Send for DisjointSlices<'_, T> {}

impl<'a, T> DisjointSlices<'a, T> {
    /// Borrow `data` mutably for the lifetime of the splitter.
    pub fn new(data: &'a mut [T]) -> Self {
        Self {
            ptr: data.as_mut_ptr(),
            len: data.len(),
            _borrow: std::marker::PhantomData,
        }
    }

    /// Where item `i` is (or would be), for [`prefetch`]: never
    /// dereferenced here.
    pub fn address_of(&self, i: usize) -> *const T {
        self.ptr.wrapping_add(i)
    }

    /// Item `i`.
    ///
    /// # Safety
    /// No other live reference may point to it.
    #[inline]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn item(&self, i: usize) -> &mut T {
        assert!(i < self.len, "index out of bounds");
        // SAFETY: in bounds (checked) and unaliased (the caller's contract).
        unsafe { &mut *self.ptr.add(i) }
    }

    /// [`Self::item`] without its bounds check in release builds, for the
    /// time step's passes, whose indices come from the triangulation's
    /// validated index arrays (the checks were about 2% of a step's
    /// instructions).
    ///
    /// # Safety
    /// `i` must be in bounds, and no other live reference may point to it.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn item_unchecked(&self, i: usize) -> &mut T {
        debug_assert!(i < self.len, "index out of bounds");
        // SAFETY: the caller's contract.
        unsafe { &mut *self.ptr.add(i) }
    }

    /// [`Self::range`] without its bounds check in release builds (see
    /// [`Self::item_unchecked`]).
    ///
    /// # Safety
    /// `begin <= end <= len`, and no two live sub-slices may overlap.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range_unchecked(&self, begin: usize, end: usize) -> &mut [T] {
        debug_assert!(begin <= end && end <= self.len, "range out of bounds");
        // SAFETY: the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(begin), end - begin) }
    }

    /// The sub-slice `begin..end`.
    ///
    /// # Safety
    /// No two live sub-slices may overlap.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, begin: usize, end: usize) -> &mut [T] {
        assert!(begin <= end && end <= self.len, "range out of bounds");
        // SAFETY: in bounds (checked) and disjoint (the caller's contract).
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(begin), end - begin) }
    }
}

/// Start loading the cache line holding `*item` into the L1 cache without
/// waiting for it; no effect on any result (a hint the CPU may drop, which
/// never faults). Passes over large systems read through index arrays in an
/// order the hardware prefetchers do not foresee: they call this a few items
/// ahead (a no-op on architectures other than x86-64).
#[inline(always)]
pub fn prefetch<T>(item: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of the x86-64 baseline, and a prefetch reads nothing
    // architecturally: any address, valid or not, is allowed.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(item.cast::<i8>());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = item;
}

/// Whether a system of `cells` cells is large enough for [`prefetch`] to
/// pay: its per-step data (about 700 bytes per cell) no longer fits a 2 MB L2
/// cache. Below, everything is cached already and the look-ahead only adds
/// instructions (about 190 per cell-step, +11%, at 1024 cells).
#[inline]
pub fn prefetch_pays(cells: usize) -> bool {
    cells >= 8192
}

/// Passes over fewer than twice this many items run on the calling thread
/// (same arithmetic either way); parallel passes hand out chunks of at least
/// this many. At 1024, a step of 4096 cells runs 1.3x faster on two threads
/// than on one (docs/benchmarks.md, section 2); at 4096 it ran on one.
pub const PARALLEL_GRAIN: usize = 1024;

/// Whether a pass over `items` elements is worth splitting across threads.
#[inline]
pub fn parallel(items: usize) -> bool {
    items >= 2 * PARALLEL_GRAIN && rayon::current_num_threads() > 1
}

/// Run `op` on a worker thread of the current rayon pool, the caller
/// waiting, unless the caller is a worker already or the pool has one
/// thread (then `op` runs here). Each parallel pass started from outside the
/// pool hands its work to sleeping workers and puts the caller to sleep
/// until they finish; started from a worker, it keeps the worker busy with
/// its own share while the others, still spinning from the last pass, steal
/// the rest. Loops of time steps run this way: at N = 4096 on two threads,
/// `vmsoft simulate` ran 1.1-1.3x faster than when it stepped from the main
/// thread (docs/benchmarks.md, section 2, session 8).
pub fn on_pool_worker<R: Send>(op: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() || rayon::current_num_threads() == 1 {
        op()
    } else {
        rayon::scope(|_| op())
    }
}

/// A periodic Voronoi tessellation: the triangulation and its cell geometry,
/// with convenience accessors in the caller's cell order.
#[derive(Debug, Clone)]
pub struct Tessellation {
    triangulation: PeriodicTriangulation,
    geometry: VoronoiGeometry,
}

impl Tessellation {
    /// Tessellate `points` in `periodic_box`.
    pub fn new(points: &[[f64; 2]], periodic_box: PeriodicBox) -> Result<Self, GeometryError> {
        let triangulation = PeriodicTriangulation::new(points, periodic_box)?;
        Ok(Self::from_triangulation(triangulation))
    }

    /// Wrap an existing triangulation and compute its cells.
    pub fn from_triangulation(triangulation: PeriodicTriangulation) -> Self {
        let mut geometry = VoronoiGeometry::default();
        geometry.compute(&triangulation);
        Self {
            triangulation,
            geometry,
        }
    }

    /// The underlying triangulation.
    pub fn triangulation(&self) -> &PeriodicTriangulation {
        &self.triangulation
    }

    /// The cell geometry.
    pub fn geometry(&self) -> &VoronoiGeometry {
        &self.geometry
    }

    /// Cell areas `A_i`.
    pub fn areas(&self) -> &[f64] {
        &self.geometry.areas
    }

    /// Cell perimeters `P_i`.
    pub fn perimeters(&self) -> &[f64] {
        &self.geometry.perimeters
    }

    /// Every Delaunay edge once as a cell pair `[i, j]` with `i <= j` (equal
    /// only for fewer than a handful of points, where a cell touches its own
    /// image), sorted, with the length of its dual Voronoi edge (zero where
    /// the edge is degenerate, e.g. on a square lattice). `3N` entries.
    pub fn neighbor_pairs(&self) -> (Vec<[u32; 2]>, Vec<f64>) {
        let tri = &self.triangulation;
        let fans = tri.fans();
        let mut pairs: Vec<([u32; 2], f64)> = Vec::with_capacity(3 * tri.n_cells());
        for (t, v) in tri.triangles().iter().enumerate() {
            for k in 0..3 {
                let (t2, k2) = PeriodicTriangulation::unpack_corner(tri.adjacency()[t][k]);
                if (t2, k2) < (t, k) {
                    continue;
                }
                let ka = (k + 1) % 3;
                let a = v[ka];
                let b = v[(k + 2) % 3];
                let w1 = self.geometry.vertices[fans.slot_of_corner[t][ka] as usize];
                let w2 = self.geometry.vertices[fans.slot_of_corner[t2][(k2 + 2) % 3] as usize];
                let length = ((w1[0] - w2[0]).powi(2) + (w1[1] - w2[1]).powi(2)).sqrt();
                pairs.push(([a.min(b), a.max(b)], length));
            }
        }
        pairs.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
        pairs.into_iter().unzip()
    }

    /// Triangles as cell triples, counter-clockwise.
    pub fn triangles(&self) -> &[[u32; 3]] {
        self.triangulation.triangles()
    }

    /// Voronoi vertices (one per triangle: its circumcentre), wrapped into the box.
    pub fn vertices(&self) -> Vec<[f64; 2]> {
        let tri = &self.triangulation;
        let b = tri.periodic_box();
        tri.triangles()
            .iter()
            .zip(&self.geometry.circumcentres)
            .map(|(v, u)| {
                let a = tri.positions()[v[0] as usize];
                let wrap = |x: f64, side: f64| {
                    let w = x - side * (x / side).floor();
                    if w >= side {
                        w - side
                    } else {
                        w
                    }
                };
                [wrap(a[0] + u[0], b.lx()), wrap(a[1] + u[1], b.ly())]
            })
            .collect()
    }

    /// Cell `i`'s polygon, counter-clockwise, in absolute coordinates around its
    /// wrapped centre (vertices may lie outside the box).
    pub fn polygon(&self, i: usize) -> Vec<[f64; 2]> {
        let fans = self.triangulation.fans();
        let c = self.triangulation.positions()[i];
        fans.row(i)
            .map(|s| {
                let w = self.geometry.vertices[s];
                [c[0] + w[0], c[1] + w[1]]
            })
            .collect()
    }

    /// Number of Voronoi edges of each cell with length above `min_length`
    /// (pass 0 to count only non-degenerate edges).
    pub fn edge_counts(&self, min_length: f64) -> Vec<u32> {
        let fans = self.triangulation.fans();
        let w = &self.geometry.vertices;
        (0..self.triangulation.n_cells())
            .map(|i| {
                let (b, e) = (fans.row(i).start, fans.row(i).end);
                (b..e)
                    .filter(|&s| {
                        let n = if s + 1 == e { b } else { s + 1 };
                        let d = [w[n][0] - w[s][0], w[n][1] - w[s][1]];
                        (d[0] * d[0] + d[1] * d[1]).sqrt() > min_length
                    })
                    .count() as u32
            })
            .collect()
    }

    /// Shape index `p_i = P_i / sqrt(<A>)` with `<A>` the mean cell area.
    pub fn shape_indices(&self) -> Vec<f64> {
        let n = self.triangulation.n_cells() as f64;
        let mean_area = self.triangulation.periodic_box().area() / n;
        let scale = 1.0 / mean_area.sqrt();
        self.geometry.perimeters.iter().map(|p| p * scale).collect()
    }
}
