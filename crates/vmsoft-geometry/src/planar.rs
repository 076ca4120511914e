//! Incremental planar Delaunay triangulation (Lawson insertion with exact,
//! perturbed predicates). Used once per build, on the points of the primary box
//! plus a band of their periodic images; the periodic triangulation is then
//! read off it (see `triangulation.rs`).
//!
//! Points are inserted in Hilbert-curve order and located by a visibility walk
//! from the previous insertion, which makes the build O(N log N) overall (the
//! sort) and close to O(N) in practice.

use crate::predicates::{in_circle_perturbed, orient2d};

pub(crate) const NONE: u32 = u32::MAX;

/// Where a located point lies relative to a triangle.
enum Location {
    Inside(u32),
    OnEdge(u32, usize),
    OnVertex(u32),
}

/// Classify a point with non-negative orientations `orients[k]` against the
/// edges opposite each corner of triangle `t`.
fn classify(t: u32, v: [u32; 3], orients: [f64; 3]) -> Location {
    let mut zeros = [0usize; 3];
    let mut count = 0;
    for (k, &o) in orients.iter().enumerate() {
        if o == 0.0 {
            zeros[count] = k;
            count += 1;
        }
    }
    match count {
        0 => Location::Inside(t),
        1 => Location::OnEdge(t, zeros[0]),
        _ => Location::OnVertex(v[3 - zeros[0] - zeros[1]]),
    }
}

/// A planar Delaunay triangulation of `points` plus three enclosing
/// "super" vertices (the last three indices).
pub(crate) struct PlanarDelaunay {
    pub points: Vec<[f64; 2]>,
    pub triangles: Vec<[u32; 3]>,
    pub adjacency: Vec<[u32; 3]>,
    stack: Vec<(u32, usize)>,
}

/// Result of a failed insertion: two input points coincide.
pub(crate) struct Coincident(pub u32, pub u32);

impl PlanarDelaunay {
    /// Triangulate `points` (all distinct after rounding), inserted in `order`.
    pub fn build(mut points: Vec<[f64; 2]>, order: &[u32]) -> Result<Self, Coincident> {
        let n = points.len();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &points {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        // A power-of-two scale keeps the super vertices exact and far away.
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1.0);
        let scale = 2f64.powi(extent.log2().ceil() as i32 + 5);
        let centre = [
            ((lo[0] + hi[0]) * 0.5).round(),
            ((lo[1] + hi[1]) * 0.5).round(),
        ];
        points.push([centre[0] - scale, centre[1] - scale]);
        points.push([centre[0] + scale, centre[1] - scale]);
        points.push([centre[0], centre[1] + scale]);
        let s = n as u32;
        let mut dt = Self {
            points,
            triangles: Vec::with_capacity(2 * n + 8),
            adjacency: Vec::with_capacity(2 * n + 8),
            stack: Vec::with_capacity(64),
        };
        dt.triangles.push([s, s + 1, s + 2]);
        dt.adjacency.push([NONE; 3]);
        let mut hint = 0u32;
        for &p in order {
            hint = dt.insert(p, hint)?;
        }
        Ok(dt)
    }

    /// Number of real (non-super) points.
    pub fn n_real(&self) -> usize {
        self.points.len() - 3
    }

    fn locate(&self, p: u32, start: u32) -> Location {
        let q = self.points[p as usize];
        let mut t = start;
        let limit = 4 * self.triangles.len() + 16;
        for rotation in 0..limit {
            let v = self.triangles[t as usize];
            let mut moved = false;
            let mut orients = [0.0; 3];
            for i in 0..3 {
                let k = (i + rotation) % 3;
                let a = self.points[v[(k + 1) % 3] as usize];
                let b = self.points[v[(k + 2) % 3] as usize];
                let o = orient2d(a, b, q);
                if o < 0.0 {
                    let next = self.adjacency[t as usize][k];
                    if next != NONE {
                        t = next;
                        moved = true;
                        break;
                    }
                }
                orients[k] = o;
            }
            if moved {
                continue;
            }
            return classify(t, v, orients);
        }
        // A visibility walk cannot cycle in a Delaunay triangulation; scan as a guard.
        self.locate_by_scan(q)
    }

    #[cold]
    fn locate_by_scan(&self, q: [f64; 2]) -> Location {
        for (t, v) in self.triangles.iter().enumerate() {
            let o: Vec<f64> = (0..3)
                .map(|k| {
                    orient2d(
                        self.points[v[(k + 1) % 3] as usize],
                        self.points[v[(k + 2) % 3] as usize],
                        q,
                    )
                })
                .collect();
            if o.iter().all(|&x| x >= 0.0) {
                return classify(t as u32, *v, [o[0], o[1], o[2]]);
            }
        }
        unreachable!("the super triangle contains every point")
    }

    fn relink(&mut self, neighbour: u32, old: u32, new: u32) {
        if neighbour == NONE {
            return;
        }
        for slot in self.adjacency[neighbour as usize].iter_mut() {
            if *slot == old {
                *slot = new;
                return;
            }
        }
    }

    fn opposite_corner(&self, neighbour: u32, t: u32) -> usize {
        let a = self.adjacency[neighbour as usize];
        (0..3).find(|&k| a[k] == t).expect("adjacency is symmetric")
    }

    fn insert(&mut self, p: u32, hint: u32) -> Result<u32, Coincident> {
        match self.locate(p, hint) {
            Location::OnVertex(q) => return Err(Coincident(p, q)),
            Location::Inside(t) => self.split_triangle(t, p),
            Location::OnEdge(t, k) => self.split_edge(t, k, p),
        }
        let mut last = NONE;
        while let Some((t, k)) = self.stack.pop() {
            last = t;
            let n = self.adjacency[t as usize][k];
            if n == NONE {
                continue;
            }
            let j = self.opposite_corner(n, t);
            let v = self.triangles[t as usize];
            let s = self.triangles[n as usize][j];
            let pt = |i: u32| self.points[i as usize];
            if in_circle_perturbed(pt(v[0]), pt(v[1]), pt(v[2]), pt(s)) {
                self.flip(t, k, n, j);
                self.stack.push((t, 0));
                self.stack.push((n, 0));
            }
        }
        Ok(last)
    }

    /// Split triangle `t = (a, b, c)` around interior point `p` into three, with `p` first.
    fn split_triangle(&mut self, t: u32, p: u32) {
        let [a, b, c] = self.triangles[t as usize];
        let [na, nb, nc] = self.adjacency[t as usize];
        let t1 = self.triangles.len() as u32;
        let t2 = t1 + 1;
        self.triangles[t as usize] = [p, b, c];
        self.adjacency[t as usize] = [na, t1, t2];
        self.triangles.push([p, c, a]);
        self.adjacency.push([nb, t2, t]);
        self.triangles.push([p, a, b]);
        self.adjacency.push([nc, t, t1]);
        self.relink(nb, t, t1);
        self.relink(nc, t, t2);
        self.stack.extend([(t, 0), (t1, 0), (t2, 0)]);
    }

    /// Split the edge opposite corner `k` of `t`, on which `p` lies, and the
    /// neighbouring triangle: four triangles, each with `p` first.
    fn split_edge(&mut self, t: u32, k: usize, p: u32) {
        let v = self.triangles[t as usize];
        let (a, b, c) = (v[k], v[(k + 1) % 3], v[(k + 2) % 3]);
        let n = self.adjacency[t as usize][k];
        let j = self.opposite_corner(n, t);
        let d = self.triangles[n as usize][j];
        let x1 = self.adjacency[t as usize][(k + 1) % 3];
        let x2 = self.adjacency[t as usize][(k + 2) % 3];
        let y1 = self.adjacency[n as usize][(j + 1) % 3];
        let y2 = self.adjacency[n as usize][(j + 2) % 3];
        let t1 = self.triangles.len() as u32;
        let t3 = t1 + 1;
        self.triangles[t as usize] = [p, c, a];
        self.adjacency[t as usize] = [x1, t1, t3];
        self.triangles[n as usize] = [p, b, d];
        self.adjacency[n as usize] = [y1, t3, t1];
        self.triangles.push([p, a, b]);
        self.adjacency.push([x2, n, t]);
        self.triangles.push([p, d, c]);
        self.adjacency.push([y2, t, n]);
        self.relink(x2, t, t1);
        self.relink(y2, n, t3);
        self.stack.extend([(t, 0), (n, 0), (t1, 0), (t3, 0)]);
    }

    /// Flip the edge opposite corner `k` of `t` (shared with `n`, whose corner `j`
    /// is opposite it). Afterwards `t = (r, p, s)` and `n = (r, s, q)`.
    fn flip(&mut self, t: u32, k: usize, n: u32, j: usize) {
        let v = self.triangles[t as usize];
        let (r, p, q) = (v[k], v[(k + 1) % 3], v[(k + 2) % 3]);
        let s = self.triangles[n as usize][j];
        let a = self.adjacency[t as usize][(k + 1) % 3];
        let b = self.adjacency[t as usize][(k + 2) % 3];
        let c = self.adjacency[n as usize][(j + 1) % 3];
        let d = self.adjacency[n as usize][(j + 2) % 3];
        self.triangles[t as usize] = [r, p, s];
        self.adjacency[t as usize] = [c, n, b];
        self.triangles[n as usize] = [r, s, q];
        self.adjacency[n as usize] = [d, a, t];
        self.relink(a, t, n);
        self.relink(c, n, t);
    }
}

/// Hilbert-curve index of a point on a `2^16 x 2^16` grid (for insertion order).
pub(crate) fn hilbert_index(mut x: u32, mut y: u32) -> u64 {
    let mut d: u64 = 0;
    let mut s: u32 = 1 << 15;
    while s > 0 {
        let rx = u32::from((x & s) > 0);
        let ry = u32::from((y & s) > 0);
        d += (s as u64) * (s as u64) * ((3 * rx) ^ ry) as u64;
        if ry == 0 {
            if rx == 1 {
                x = 0xFFFF - x;
                y = 0xFFFF - y;
            }
            std::mem::swap(&mut x, &mut y);
        }
        s >>= 1;
    }
    d
}

/// Indices of `points` sorted along a Hilbert curve over their bounding box
/// (used for insertion order and for memory locality of cells).
pub fn hilbert_order(points: &[[f64; 2]]) -> Vec<u32> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(f64::MIN_POSITIVE);
    let cells = 65535.0 / span;
    let mut keyed: Vec<(u64, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let x = ((p[0] - lo[0]) * cells) as u32;
            let y = ((p[1] - lo[1]) * cells) as u32;
            (hilbert_index(x.min(65535), y.min(65535)), i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}
