//! Voronoi cells of a periodic triangulation: vertices (circumcentres),
//! polygons, areas, perimeters and edge lengths.
//!
//! All quantities are computed in local frames (a triangle's circumcentre
//! relative to its corner 0, a polygon vertex relative to its own cell), so
//! no coordinate of the size of the box enters a difference and no periodic
//! image is ever materialised.

use crate::triangulation::PeriodicTriangulation;
use crate::{GeometryError, PeriodicBox};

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
/// (`fans.start[i]..fans.start[i + 1]`), counter-clockwise, relative to the
/// cell centre. Area `A_i = 1/2 sum_s w_s x w_{s+1}`; perimeter
/// `P_i = sum_s |w_{s+1} - w_s|`.
#[derive(Debug, Clone, Default)]
pub struct VoronoiGeometry {
    /// Per triangle: corners 1 and 2 relative to corner 0.
    pub edge_vectors: Vec<[[f64; 2]; 2]>,
    /// Per triangle: circumcentre relative to corner 0.
    pub circumcentres: Vec<[f64; 2]>,
    /// Per fan slot: the Voronoi vertex relative to that slot's cell centre.
    pub vertices: Vec<[f64; 2]>,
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

    /// Circumcentres and edge vectors of every triangle.
    pub fn compute_circumcentres(&mut self, tri: &PeriodicTriangulation) {
        let b = tri.periodic_box();
        let pos = tri.positions();
        let nt = tri.triangles().len();
        self.edge_vectors.resize(nt, [[0.0; 2]; 2]);
        self.circumcentres.resize(nt, [0.0; 2]);
        for (t, (v, o)) in tri.triangles().iter().zip(tri.offsets()).enumerate() {
            let (e1, e2) = triangle_edges(b, pos, v, o);
            self.edge_vectors[t] = [e1, e2];
            self.circumcentres[t] = circumcentre_from_origin(e1, e2);
        }
    }

    /// Polygon vertices, areas and perimeters (needs the circumcentres).
    pub fn compute_cells(&mut self, tri: &PeriodicTriangulation) {
        let fans = tri.fans();
        let n = tri.n_cells();
        self.vertices.resize(fans.corners.len(), [0.0; 2]);
        self.areas.resize(n, 0.0);
        self.perimeters.resize(n, 0.0);
        for (slot, &packed) in fans.corners.iter().enumerate() {
            let (t, k) = PeriodicTriangulation::unpack_corner(packed);
            let u = self.circumcentres[t];
            self.vertices[slot] = if k == 0 {
                u
            } else {
                let r = self.edge_vectors[t][k - 1];
                [u[0] - r[0], u[1] - r[1]]
            };
        }
        for i in 0..n {
            let (begin, end) = (fans.start[i] as usize, fans.start[i + 1] as usize);
            let w = &self.vertices[begin..end];
            let (mut twice_area, mut perimeter) = (0.0, 0.0);
            let mut last = w[w.len() - 1];
            for &p in w {
                twice_area += last[0] * p[1] - last[1] * p[0];
                perimeter += ((p[0] - last[0]).powi(2) + (p[1] - last[1]).powi(2)).sqrt();
                last = p;
            }
            self.areas[i] = 0.5 * twice_area;
            self.perimeters[i] = perimeter;
        }
    }
}

/// Corners 1 and 2 of a triangle relative to corner 0.
#[inline]
pub fn triangle_edges(
    b: &PeriodicBox,
    pos: &[[f64; 2]],
    v: &[u32; 3],
    o: &[[i32; 2]; 3],
) -> ([f64; 2], [f64; 2]) {
    let a = pos[v[0] as usize];
    let p = b.shifted(pos[v[1] as usize], o[1]);
    let q = b.shifted(pos[v[2] as usize], o[2]);
    ([p[0] - a[0], p[1] - a[1]], [q[0] - a[0], q[1] - a[1]])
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
                let p = [a[0] + u[0], a[1] + u[1]];
                [
                    p[0] - b.lx() * (p[0] / b.lx()).floor(),
                    p[1] - b.ly() * (p[1] / b.ly()).floor(),
                ]
            })
            .collect()
    }

    /// Cell `i`'s polygon, counter-clockwise, in absolute coordinates around its
    /// wrapped centre (vertices may lie outside the box).
    pub fn polygon(&self, i: usize) -> Vec<[f64; 2]> {
        let fans = self.triangulation.fans();
        let c = self.triangulation.positions()[i];
        (fans.start[i]..fans.start[i + 1])
            .map(|s| {
                let w = self.geometry.vertices[s as usize];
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
                let (b, e) = (fans.start[i] as usize, fans.start[i + 1] as usize);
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
