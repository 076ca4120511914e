//! The periodic Delaunay triangulation on a rectangular torus, and its
//! maintenance by exact edge flips as the points move.
//!
//! Each triangle is stored once, as three cell indices in counter-clockwise
//! order with the periodic image offset of each corner (corner 0 always at
//! offset zero): its geometry is `pos[v_k] + off_k * (lx, ly)`. Adjacency
//! stores, for the edge opposite corner `k`, the neighbouring triangle and
//! the corner of it opposite the same edge. Frames of two neighbours differ by
//! a lattice translation read off a shared vertex.
//!
//! The build triangulates the points plus a band of their images in the plane
//! (exact, perturbed predicates: ties are broken identically for every image),
//! then keeps each triangle whose lexicographically smallest corner lies in the
//! primary box. It accepts the result only if every kept triangle's circumdisk
//! lies inside the band and exactly `2N` were kept, which proves it is the
//! unique (perturbed) periodic Delaunay triangulation; otherwise it widens the
//! band and retries.

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use crate::lanes::wide_lanes;
use crate::planar::{hilbert_order, PlanarDelaunay, NONE};
use crate::predicates::{in_circle_perturbed, orient2d};
use crate::voronoi::{parallel, prefetch, prefetch_pays, DisjointSlices, PARALLEL_GRAIN};
use crate::{GeometryError, PeriodicBox};

/// How far ahead (in triangles) the Delaunay sweep prefetches the
/// coordinates of the neighbours it will read.
const PREFETCH_TRIANGLES: usize = 16;

/// How many cells ahead a build's fan walk along the Hilbert curve loads
/// the per-cell arrays it reads.
const FAN_PREFETCH_CELLS: usize = 16;

/// The offset of the last byte of a triangle's corner record
/// (`[[f64; 2]; 3]`), for prefetching the line it ends in.
const RECORD_LAST_BYTE: usize = std::mem::size_of::<[[f64; 2]; 3]>() - 1;

/// A pair of cells whose Delaunay edge changed in one update.
///
/// A flip is a T1 neighbour exchange: the edge `lost[0]-lost[1]` disappears and
/// `gained[0]-gained[1]` appears. After a full rebuild (rare, see
/// [`UpdateReport::rebuilt`]) the pairing is not known: lost edges are then
/// reported with `gained = [NO_CELL; 2]` and gained edges with `lost = [NO_CELL; 2]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EdgeFlip {
    /// The two cells that stop being neighbours.
    pub lost: [u32; 2],
    /// The two cells that become neighbours.
    pub gained: [u32; 2],
}

/// Placeholder cell index in [`EdgeFlip`] for an unpaired change.
pub const NO_CELL: u32 = u32::MAX;

/// What one [`PeriodicTriangulation::displace`] call did to the topology.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UpdateReport {
    /// Edge flips made (each one a T1 event).
    pub flips: usize,
    /// Local repair rounds: each halves the remaining move of the cells of
    /// the triangles that the move would invert.
    pub substeps: usize,
    /// Whether the update fell back to rebuilding the triangulation from scratch.
    pub rebuilt: bool,
}

/// Cumulative counters over the life of a triangulation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopologyCounters {
    /// Total edge flips.
    pub flips: u64,
    /// Total local repair rounds (moves of cells around a triangle that
    /// would invert, split in half).
    pub substeps: u64,
    /// Total full rebuilds after the initial build.
    pub rebuilds: u64,
}

/// For each cell, the triangle corners around it in counter-clockwise order.
///
/// Rows with spare capacity: cell `i` owns `corners[start[i]..start[i] +
/// capacity[i]]` and uses the first `len[i]` of them ([`Self::row`]), so a
/// flip, which changes four cells' fans by one corner each, is absorbed by
/// re-walking just those four rows. A row that outgrows its capacity moves
/// to the end of `corners`, leaving its old slots unused, until so many are
/// unused that all rows are laid out afresh. Unused slots hold
/// [`Self::UNUSED`].
#[derive(Debug, Clone, Default)]
pub struct CellFans {
    /// Row starts, one per cell, in cell order except for moved rows.
    pub start: Vec<u32>,
    /// Slots owned by each row.
    pub capacity: Vec<u32>,
    /// Corners in use in each row (the cell's number of Delaunay edges).
    pub len: Vec<u32>,
    /// Packed corners `(triangle << 2) | corner`, CCW around each cell.
    pub corners: Vec<u32>,
    /// For each triangle and corner, its position in `corners`.
    pub slot_of_corner: Vec<[u32; 3]>,
    /// For each slot, the cell whose fan holds it.
    pub cell_of_slot: Vec<u32>,
    /// Slots left behind by moved rows since the last full rebuild.
    dead_slots: usize,
}

/// A triangulation's fans with the value each slot holds
/// ([`PeriodicTriangulation::fan_slots`]): the rows' starts and lengths
/// ([`CellFans::start`], [`CellFans::len`]) and the values, as slices, so
/// that a loop over cells keeps them in registers (through a reference to
/// the fans, the compiler loaded the vectors' addresses again for every
/// cell: 15 instructions per cell in the candidate pass).
#[derive(Debug, Clone, Copy)]
pub struct FanSlots<'a> {
    start: &'a [u32],
    len: &'a [u32],
    values: &'a [[f64; 2]],
}

impl<'a> FanSlots<'a> {
    /// The slots of `fans`, holding `values`.
    fn new(fans: &'a CellFans, values: &'a [[f64; 2]]) -> Self {
        Self {
            start: &fans.start,
            len: &fans.len,
            values,
        }
    }

    /// The values of cell `i`'s slots, in its fan's counter-clockwise order
    /// ([`CellFans::row`]).
    #[inline(always)]
    pub fn row(&self, i: usize) -> &'a [[f64; 2]] {
        let begin = self.start[i] as usize;
        &self.values[begin..begin + self.len[i] as usize]
    }

    /// Every slot's value.
    #[inline]
    pub fn values(&self) -> &'a [[f64; 2]] {
        self.values
    }
}

/// The fan slots of a triangulation, open for writing over its Voronoi
/// vertices ([`PeriodicTriangulation::fan_vertices_to_overwrite`]).
#[derive(Debug)]
pub struct FanSlotsMut<'a> {
    /// The fans, which lay the slots out.
    pub fans: &'a CellFans,
    /// One value per slot: on return the Voronoi vertex
    /// ([`PeriodicTriangulation::fan_vertices`]), then the caller's.
    pub values: &'a mut [[f64; 2]],
    /// The triangles' corner coordinates
    /// ([`PeriodicTriangulation::triangle_coordinates`]).
    pub coords: &'a [[[f64; 2]; 3]],
}

/// Spare slots given to every row at a full rebuild of the fans, and to a
/// row when it moves (but never fewer than [`CellFans::MIN_CAPACITY`] slots
/// in all).
const FAN_HEADROOM: u32 = 2;

/// `candidate = snap(position + move)` for one chunk of points, which
/// starts at a multiple of [`PARALLEL_GRAIN`]; whether every move is below
/// `limit` in each coordinate (a non-finite one is not). `outside[g]` says
/// whether a candidate of the chunk's `g`-th block of [`PARALLEL_GRAIN`]
/// points left the box (so that a commit need look for wraps only there).
/// A plain loop over slices, so that it inlines into each pass's chunks.
#[inline(always)]
fn candidates_of(
    b: &PeriodicBox,
    positions: &[[f64; 2]],
    moves: &[[f64; 2]],
    candidate: &mut [[f64; 2]],
    limit: f64,
    outside: &mut [bool],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::wide_lanes() {
        // SAFETY: `wide_lanes` checked for AVX2.
        return unsafe { wide::candidates_of(b, positions, moves, candidate, limit, outside) };
    }
    candidates_one_by_one(b, positions, moves, candidate, limit, outside)
}

/// [`candidates_of`] one point at a time (the portable build).
fn candidates_one_by_one(
    b: &PeriodicBox,
    positions: &[[f64; 2]],
    moves: &[[f64; 2]],
    candidate: &mut [[f64; 2]],
    limit: f64,
    outside: &mut [bool],
) -> bool {
    let mut fine = true;
    let (lx, ly) = (b.lx(), b.ly());
    let blocks = candidate
        .chunks_mut(PARALLEL_GRAIN)
        .zip(positions.chunks(PARALLEL_GRAIN))
        .zip(moves.chunks(PARALLEL_GRAIN));
    for (((candidate, positions), moves), outside) in blocks.zip(outside) {
        // The largest bit pattern of each coordinate: for the grid values
        // `snap` gives (never -0.0), `0 <= x < side` is `bits(x) <
        // bits(side)`, a negative x having the sign bit set. Two integer
        // maxima per point instead of four comparisons.
        let mut highest = [0u64; 2];
        for ((c, p), d) in candidate.iter_mut().zip(positions).zip(moves) {
            fine &= d[0].abs() < limit && d[1].abs() < limit;
            *c = [b.snap(p[0] + d[0]), b.snap(p[1] + d[1])];
            highest = [
                highest[0].max(c[0].to_bits()),
                highest[1].max(c[1].to_bits()),
            ];
        }
        *outside = highest[0] >= lx.to_bits() || highest[1] >= ly.to_bits();
    }
    fine
}

/// The slots a row of `len` corners gets when it is laid out.
fn row_capacity(len: u32) -> u32 {
    (len + FAN_HEADROOM).max(CellFans::MIN_CAPACITY)
}

/// Each slot's Voronoi vertex ([`PeriodicTriangulation::fan_vertices`]) for the corners
/// `row` of one fan row, from their triangles' corner coordinates `coords`
/// (the frame of [`CircumcentreFrame::of`], the same bits as the sweep's).
fn copy_row_vertices(row: &[u32], coords: &[[[f64; 2]; 3]], vertices: &mut [[f64; 2]]) {
    for (&packed, vertex) in row.iter().zip(vertices) {
        let (t, k) = unpack(packed);
        *vertex = CircumcentreFrame::of(&coords[t as usize]).0.vertex_from[k];
    }
}

/// A full rebuild of the fans lays the rows out afresh once more than one
/// slot in this many is left behind by moved rows.
const FAN_DEAD_FRACTION: usize = 8;

impl CellFans {
    /// The value of an unused slot in [`Self::corners`].
    pub const UNUSED: u32 = u32::MAX;

    /// Every row owns at least this many slots, so that a kernel may store
    /// a whole group of eight per-vertex values (one register per pair of
    /// slots) into any row of up to eight corners without masking: on Zen 3
    /// masked stores made the polygon pass of the forces 13% slower.
    pub const MIN_CAPACITY: u32 = 8;

    /// The slots of cell `i`'s fan, counter-clockwise.
    #[inline]
    pub fn row(&self, i: usize) -> std::ops::Range<usize> {
        let begin = self.start[i] as usize;
        begin..begin + self.len[i] as usize
    }

    /// The slots before and after `slot` in its cell's counter-clockwise fan.
    #[inline]
    pub fn neighbours_of_slot(&self, slot: usize) -> (usize, usize) {
        let c = self.cell_of_slot[slot] as usize;
        let range = self.row(c);
        let (begin, end) = (range.start, range.end);
        let before = if slot == begin { end - 1 } else { slot - 1 };
        let after = if slot + 1 == end { begin } else { slot + 1 };
        (before, after)
    }
}

#[inline]
fn pack(t: u32, k: usize) -> u32 {
    (t << 2) | k as u32
}

#[inline]
fn unpack(x: u32) -> (u32, usize) {
    (x >> 2, (x & 3) as usize)
}

/// [`prev`] as a table over the two bits of a packed corner, for corners
/// read at run time (no branch; entry 3 is never used).
const PREVIOUS_CORNER: [usize; 4] = [2, 0, 1, 0];

#[inline]
fn next(k: usize) -> usize {
    if k == 2 {
        0
    } else {
        k + 1
    }
}

#[inline]
fn prev(k: usize) -> usize {
    if k == 0 {
        2
    } else {
        k - 1
    }
}

#[inline]
fn sub_offset(a: [i32; 2], b: [i32; 2]) -> [i32; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
fn add_offset(a: [i32; 2], b: [i32; 2]) -> [i32; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// The periodic Delaunay triangulation of `N` points on a torus, with its
/// dual Voronoi structure (see [`crate::VoronoiGeometry`]).
#[derive(Debug, Clone)]
pub struct PeriodicTriangulation {
    periodic_box: PeriodicBox,
    positions: Vec<[f64; 2]>,
    triangles: Vec<[u32; 3]>,
    offsets: Vec<[[i32; 2]; 3]>,
    // Corner coordinates of every triangle in one of its periodic frames (a
    // lattice translate of the frame `offsets` describes): exact grid values,
    // refreshed with every move and flip, so predicates and circumcentres never
    // gather positions again.
    coords: Vec<[[f64; 2]; 3]>,
    adjacency: Vec<[u32; 3]>,
    vertex_corner: Vec<u32>,
    fans: CellFans,
    // Per fan slot in use, its Voronoi vertex (the circumcentre of its
    // triangle) relative to the row's cell, the same bits as the corner's
    // `CircumcentreFrame::vertex_from`; unused slots hold stale values. Kept
    // per slot so that a cell's polygon is read with contiguous loads
    // instead of a gather through its corners; `[x, y]` pairs rather than
    // separate arrays, so that the sweep that fills them writes one cache
    // line per corner. A caller may write its own values over them
    // (`fan_vertices_to_overwrite`): then `slots_hold_vertices` is false
    // until an update or a rebuild writes the vertices again.
    slot_values: Vec<[f64; 2]>,
    slots_hold_vertices: bool,
    counters: TopologyCounters,
    flips: Vec<EdgeFlip>,
    // Scratch reused by every update, so the time step does not allocate.
    candidate: Vec<[f64; 2]>,
    remaining: Vec<[f64; 2]>,
    stack: Vec<u32>,
    edge_flags: Vec<u8>,
    wraps: Vec<[i32; 2]>,
    // Per block of `PARALLEL_GRAIN` cells: whether a candidate left the box.
    outside_blocks: Vec<bool>,
    // After a commit by exchange (`commit_by_exchange`): the cells it wrapped,
    // with what was left of their moves; `remaining` is not yet formed.
    wrapped: Vec<(u32, [f64; 2])>,
    flags: Vec<u8>,
    inverted: Vec<u32>,
    marked: Vec<u32>,
    level: Vec<u8>,
    cell_stamp: Vec<u32>,
    triangle_stamp: Vec<u32>,
    stamp: u32,
    // The cells that still move in a later round of an update, and the
    // triangles around them (see `settle`).
    moving: Vec<u32>,
    around: Vec<u32>,
    local_rounds: bool,
    local_rounds_taken: u64,
    // Whether a first round's commit may exchange the arrays
    // (`commit_by_exchange`); the tests compare it with the full commit.
    exchange_commits: bool,
}

/// The complete state of a triangulation, for exact checkpoints: restoring it
/// reproduces every later update bit for bit (a fresh build would find the
/// same triangles, but in another order, which changes rounding downstream).
#[derive(Debug, Clone, PartialEq)]
pub struct TriangulationParts {
    /// Wrapped grid positions.
    pub positions: Vec<[f64; 2]>,
    /// Cells of each triangle, counter-clockwise.
    pub triangles: Vec<[u32; 3]>,
    /// Image offsets of each corner.
    pub offsets: Vec<[[i32; 2]; 3]>,
    /// Packed adjacency (see [`PeriodicTriangulation::adjacency`]).
    pub adjacency: Vec<[u32; 3]>,
    /// One packed corner per cell, where its fan starts.
    pub vertex_corner: Vec<u32>,
    /// Cumulative counters.
    pub counters: TopologyCounters,
}

/// A chunk of cells' positions, remaining moves and wraps, as the commit
/// pass zips them.
type CommitChunk<'a> = ((&'a mut [[f64; 2]], &'a mut [[f64; 2]]), &'a mut [[i32; 2]]);

/// Triangles of a fresh build: cells, corner offsets, and the adjacency
/// known from the planar triangulation (`NONE` where still to be linked).
type BuiltTriangles = (Vec<[u32; 3]>, Vec<[[i32; 2]; 3]>, Vec<[u32; 3]>);

/// Where the Lawson pass stopped.
enum FlipOutcome {
    Delaunay,
    NeedsRebuild,
}

impl PeriodicTriangulation {
    /// The most points a triangulation takes: its `2N` triangles are packed
    /// with a corner into 32 bits (`triangle << 2 | corner`), and the
    /// image band of a build adds a quarter more points, so `N <= 2^28`
    /// keeps every index below the sentinel `u32::MAX`.
    pub const MAX_POINTS: usize = 1 << 28;

    /// The shortest box side allowed, in mean point spacings
    /// `sqrt(lx ly / n)`. Below it the build's cost grows steeply: 1024
    /// random points took 0.01 s with a side of one spacing, 0.12 s at a
    /// quarter and 6 s at a tenth (Zen 5 VM, session 17). A tissue box is
    /// many cells across; a quarter of a cell is already none.
    pub const MIN_SIDE_IN_SPACINGS: f64 = 0.25;

    /// Whether `n` points may be triangulated in `periodic_box`: an error
    /// if its short side is below [`Self::MIN_SIDE_IN_SPACINGS`].
    pub fn check_box(periodic_box: &PeriodicBox, n: usize) -> Result<(), GeometryError> {
        let spacing = spacing_of(periodic_box, n.max(1));
        let (lx, ly) = (periodic_box.lx(), periodic_box.ly());
        if lx.min(ly) < Self::MIN_SIDE_IN_SPACINGS * spacing {
            return Err(GeometryError::BoxTooNarrow {
                lx,
                ly,
                n,
                spacing,
                min_fraction: Self::MIN_SIDE_IN_SPACINGS,
            });
        }
        Ok(())
    }

    /// Triangulate `points` (any real coordinates: they are wrapped into the box
    /// and rounded to its exact grid).
    ///
    /// Errors: no points, more than [`Self::MAX_POINTS`], a box side below
    /// [`Self::MIN_SIDE_IN_SPACINGS`], a NaN or infinite coordinate or one
    /// too far from the box ([`PeriodicBox::check_point`]), two points that
    /// coincide on the torus.
    pub fn new(points: &[[f64; 2]], periodic_box: PeriodicBox) -> Result<Self, GeometryError> {
        if points.is_empty() {
            return Err(GeometryError::Empty);
        }
        if points.len() > Self::MAX_POINTS {
            return Err(GeometryError::TooManyPoints {
                got: points.len(),
                max: Self::MAX_POINTS,
            });
        }
        Self::check_box(&periodic_box, points.len())?;
        let mut positions = Vec::with_capacity(points.len());
        for (index, &p) in points.iter().enumerate() {
            periodic_box.check_point(index, p)?;
            positions.push(periodic_box.wrap(p).0);
        }
        let mut tri = Self {
            positions,
            ..Self::blank(periodic_box)
        };
        tri.rebuild_topology()?;
        Ok(tri)
    }

    /// A triangulation with no points and empty scratch buffers.
    fn blank(periodic_box: PeriodicBox) -> Self {
        Self {
            periodic_box,
            positions: Vec::new(),
            triangles: Vec::new(),
            offsets: Vec::new(),
            coords: Vec::new(),
            adjacency: Vec::new(),
            vertex_corner: Vec::new(),
            fans: CellFans::default(),
            slot_values: Vec::new(),
            slots_hold_vertices: true,
            counters: TopologyCounters::default(),
            flips: Vec::new(),
            candidate: Vec::new(),
            remaining: Vec::new(),
            stack: Vec::new(),
            edge_flags: Vec::new(),
            wraps: Vec::new(),
            outside_blocks: Vec::new(),
            wrapped: Vec::new(),
            flags: Vec::new(),
            inverted: Vec::new(),
            marked: Vec::new(),
            level: Vec::new(),
            cell_stamp: Vec::new(),
            triangle_stamp: Vec::new(),
            stamp: 0,
            moving: Vec::new(),
            around: Vec::new(),
            local_rounds: true,
            local_rounds_taken: 0,
            exchange_commits: true,
        }
    }

    /// The periodic box.
    #[inline]
    pub fn periodic_box(&self) -> &PeriodicBox {
        &self.periodic_box
    }

    /// Number of cells (points).
    #[inline]
    pub fn n_cells(&self) -> usize {
        self.positions.len()
    }

    /// Positions, wrapped into the box and on the exact grid.
    #[inline]
    pub fn positions(&self) -> &[[f64; 2]] {
        &self.positions
    }

    /// Triangles as three cell indices, counter-clockwise (`2N` of them).
    #[inline]
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Periodic image offset of each triangle corner (corner 0 is `[0, 0]`).
    #[inline]
    pub fn offsets(&self) -> &[[[i32; 2]; 3]] {
        &self.offsets
    }

    /// For triangle `t` and corner `k`: the packed `(neighbour << 2) | corner`
    /// across the edge opposite `k`.
    #[inline]
    pub fn adjacency(&self) -> &[[u32; 3]] {
        &self.adjacency
    }

    /// Counter-clockwise fans of triangle corners around every cell.
    #[inline]
    pub fn fans(&self) -> &CellFans {
        &self.fans
    }

    /// Each fan slot's Voronoi vertex: the circumcentre of its corner's
    /// triangle relative to the slot's cell, the same bits as
    /// [`CircumcentreFrame::vertex_from`] (unused slots hold stale values).
    /// `None` once a caller has written over them
    /// ([`Self::fan_vertices_to_overwrite`]), until the next update.
    #[inline]
    pub fn fan_vertices(&self) -> Option<&[[f64; 2]]> {
        self.slots_hold_vertices.then_some(&self.slot_values[..])
    }

    /// Write each fan slot's Voronoi vertex again if a caller wrote over
    /// them ([`Self::fan_vertices_to_overwrite`]); nothing to do otherwise.
    /// One circumcentre per triangle, with the sweep's operations, so the
    /// same bits as an update leaves.
    pub fn restore_fan_vertices(&mut self) {
        if self.slots_hold_vertices {
            return;
        }
        let values = DisjointSlices::new(&mut self.slot_values);
        let (coords, slot_of_corner) = (&self.coords, &self.fans.slot_of_corner);
        let triangle = |t: usize| {
            let frame = CircumcentreFrame::of(&coords[t]).0;
            for (&slot, vertex) in slot_of_corner[t].iter().zip(&frame.vertex_from) {
                // SAFETY: `slot_of_corner` is one to one, so each slot is
                // written by one corner only.
                unsafe { *values.item(slot as usize) = *vertex };
            }
        };
        if parallel(self.positions.len()) {
            (0..coords.len())
                .into_par_iter()
                .with_min_len(TRIANGLE_CHUNK)
                .for_each(triangle);
        } else {
            (0..coords.len()).for_each(triangle);
        }
        self.slots_hold_vertices = true;
    }

    /// The fans with the values their slots hold now: the Voronoi vertices
    /// ([`Self::fan_vertices`]), or what a caller wrote over them since the
    /// last update.
    #[inline]
    pub fn fan_slots(&self) -> FanSlots<'_> {
        FanSlots::new(&self.fans, &self.slot_values)
    }

    /// The fan slots, holding the Voronoi vertices (formed again first if a
    /// caller has written over them), for the caller to read and then write
    /// over with values of its own, up to the next update. The force
    /// kernels of the dynamics turn each slot's vertex into the force its
    /// corner exerts, in place: a time step then streams one per-slot array
    /// instead of two, about a fifth of the memory it touches (at N = 1024
    /// it then nearly fits a 512 KiB L2 cache).
    pub fn fan_vertices_to_overwrite(&mut self) -> FanSlotsMut<'_> {
        self.restore_fan_vertices();
        self.slots_hold_vertices = false;
        FanSlotsMut {
            fans: &self.fans,
            values: &mut self.slot_values,
            coords: &self.coords,
        }
    }

    /// Cumulative flip, sub-step and rebuild counters.
    #[inline]
    pub fn counters(&self) -> TopologyCounters {
        self.counters
    }

    /// Whether the later rounds of an update (after a move was cut short to
    /// keep a triangle from inverting) may work on the triangles around the
    /// cells still moving only (the default), which gives the same results
    /// as full passes. For tests that compare the two.
    #[doc(hidden)]
    pub fn set_local_rounds(&mut self, local: bool) {
        self.local_rounds = local;
    }

    /// How many later rounds of updates worked locally (see
    /// [`Self::set_local_rounds`]). For tests.
    #[doc(hidden)]
    pub fn local_rounds_taken(&self) -> u64 {
        self.local_rounds_taken
    }

    /// The topology changes made by the last [`Self::displace`] call.
    #[inline]
    pub fn last_flips(&self) -> &[EdgeFlip] {
        &self.flips
    }

    /// Corner coordinates of every triangle in one periodic frame of that
    /// triangle (differences between corners are what matter).
    #[inline]
    pub fn triangle_coordinates(&self) -> &[[[f64; 2]; 3]] {
        &self.coords
    }

    /// The Voronoi vertex of triangle `t` (its circumcentre) relative to
    /// each of its corners, for the current positions: computed from its
    /// corner coordinates ([`Self::triangle_coordinates`]) with the same
    /// operations as the update's sweep, so the same bits as the fans'
    /// vertices ([`Self::fan_vertices`]). Not stored: at N = 2^20 the
    /// 64-byte record per triangle, written by the sweep and read back by
    /// the force pass, was about a seventh of a step's memory traffic.
    #[inline]
    pub fn circumcentre_frame(&self, t: usize) -> CircumcentreFrame {
        CircumcentreFrame::of(&self.coords[t]).0
    }

    /// Position of corner `k` of triangle `t` in the triangle's frame.
    #[inline]
    pub fn corner_position(&self, t: usize, k: usize) -> [f64; 2] {
        let v = self.triangles[t][k] as usize;
        self.periodic_box
            .shifted(self.positions[v], self.offsets[t][k])
    }

    /// Unpack an adjacency entry into `(triangle, corner)`.
    #[inline]
    pub fn unpack_corner(packed: u32) -> (usize, usize) {
        let (t, k) = unpack(packed);
        (t as usize, k)
    }

    /// The neighbouring cells of cell `i` as `(cell, image offset of that
    /// neighbour relative to i)`, CCW, one entry per Delaunay edge. Entry `s`
    /// is the neighbour across the Voronoi edge from vertex `s` to vertex `s + 1`
    /// of the cell's polygon (see [`crate::VoronoiGeometry`]).
    pub fn neighbours_of(&self, i: usize) -> Vec<(u32, [i32; 2])> {
        let f = &self.fans;
        f.row(i)
            .map(|slot| {
                let (t, k) = unpack(f.corners[slot]);
                let t = t as usize;
                let j = prev(k);
                (
                    self.triangles[t][j],
                    sub_offset(self.offsets[t][j], self.offsets[t][k]),
                )
            })
            .collect()
    }

    /// Export the full state (see [`TriangulationParts`]).
    pub fn to_parts(&self) -> TriangulationParts {
        TriangulationParts {
            positions: self.positions.clone(),
            triangles: self.triangles.clone(),
            offsets: self.offsets.clone(),
            adjacency: self.adjacency.clone(),
            vertex_corner: self.vertex_corner.clone(),
            counters: self.counters,
        }
    }

    /// Restore a state exported by [`Self::to_parts`], checking every invariant
    /// (a corrupted checkpoint is an error, never a wrong triangulation).
    pub fn from_parts(
        periodic_box: PeriodicBox,
        parts: TriangulationParts,
    ) -> Result<Self, GeometryError> {
        let n = parts.positions.len();
        let nt = parts.triangles.len();
        let bad =
            |what: &str| GeometryError::Internal(format!("invalid saved triangulation: {what}"));
        if n == 0 || nt != 2 * n || parts.offsets.len() != nt || parts.adjacency.len() != nt {
            return Err(bad("array sizes do not match"));
        }
        if parts.vertex_corner.len() != n {
            return Err(bad("vertex corners do not match the cell count"));
        }
        for p in &parts.positions {
            if !(p[0] >= 0.0 && p[0] < periodic_box.lx() && p[1] >= 0.0 && p[1] < periodic_box.ly())
                || periodic_box.snap(p[0]) != p[0]
                || periodic_box.snap(p[1]) != p[1]
            {
                return Err(bad("a position is outside the box or off the grid"));
            }
        }
        for (t, (v, a)) in parts.triangles.iter().zip(&parts.adjacency).enumerate() {
            if v.iter().any(|&c| c as usize >= n)
                || a.iter().any(|&x| (x >> 2) as usize >= nt || x & 3 == 3)
            {
                return Err(bad(&format!("triangle {t} has an index out of range")));
            }
        }
        for (i, &c) in parts.vertex_corner.iter().enumerate() {
            let (t, k) = unpack(c);
            if t as usize >= nt || k > 2 || parts.triangles[t as usize][k] as usize != i {
                return Err(bad(&format!(
                    "the fan start of cell {i} is not one of its corners"
                )));
            }
        }
        let mut tri = Self {
            periodic_box,
            positions: parts.positions,
            triangles: parts.triangles,
            offsets: parts.offsets,
            adjacency: parts.adjacency,
            vertex_corner: parts.vertex_corner,
            counters: parts.counters,
            ..Self::blank(periodic_box)
        };
        tri.refresh_coordinates();
        tri.rebuild_fans()?;
        tri.validate().map_err(|e| bad(&e))?;
        Ok(tri)
    }

    fn rebuild_topology(&mut self) -> Result<(), GeometryError> {
        let n = self.positions.len();
        let b = self.periodic_box;
        let (lx, ly) = (b.lx(), b.ly());
        let spacing = (b.area() / n as f64).sqrt();
        let mut pad = (3.0 * spacing).min(lx.max(ly));
        let limit = 4.0 * lx.max(ly) + 4.0 * spacing;
        loop {
            if let Some(found) = self.try_build(pad)? {
                let ((triangles, offsets, known), curve) = by_highest_cell(found, &self.positions);
                self.triangles = triangles;
                self.offsets = offsets;
                if self.link_adjacency(known) {
                    self.refresh_coordinates();
                    self.rebuild_fans_in_order(Some(&curve))?;
                    return Ok(());
                }
            }
            if pad >= limit {
                return Err(GeometryError::Internal(format!(
                    "no consistent periodic triangulation found with an image band of {pad}"
                )));
            }
            pad = (pad * 2.0).min(limit);
        }
    }

    /// Triangulate the points with an image band of width `pad`; `None` if the
    /// band was too thin to certify the result.
    #[allow(clippy::type_complexity)]
    fn try_build(&self, pad: f64) -> Result<Option<BuiltTriangles>, GeometryError> {
        let n = self.positions.len();
        let b = self.periodic_box;
        let (lx, ly) = (b.lx(), b.ly());
        let mut coords: Vec<[f64; 2]> = Vec::with_capacity(n + n / 4 + 64);
        let mut origin: Vec<(u32, [i32; 2])> = Vec::with_capacity(coords.capacity());
        let range = |x: f64, side: f64| {
            let lo = ((-pad - x) / side).floor() as i32 - 1;
            let hi = ((side + pad - x) / side).ceil() as i32 + 1;
            (lo, hi)
        };
        for (i, &p) in self.positions.iter().enumerate() {
            let (sx0, sx1) = range(p[0], lx);
            let (sy0, sy1) = range(p[1], ly);
            for sx in sx0..=sx1 {
                let x = p[0] + sx as f64 * lx;
                if x < -pad || x >= lx + pad {
                    continue;
                }
                for sy in sy0..=sy1 {
                    let y = p[1] + sy as f64 * ly;
                    if y < -pad || y >= ly + pad {
                        continue;
                    }
                    coords.push([x, y]);
                    origin.push((i as u32, [sx, sy]));
                }
            }
        }
        let order = hilbert_order(&coords);
        let planar = PlanarDelaunay::build(coords, &order).map_err(|c| {
            let (a, bb) = (origin[c.0 as usize].0, origin[c.1 as usize].0);
            GeometryError::CoincidentPoints {
                first: a.min(bb) as usize,
                second: a.max(bb) as usize,
                grid: b.grid(),
            }
        })?;
        let real = planar.n_real() as u32;
        let margin = 1e-6 * spacing_of(&b, n) + 1e-9 * lx.max(ly);
        let (safe_lo, safe_hi) = (
            [-pad + margin, -pad + margin],
            [lx + pad - margin, ly + pad - margin],
        );
        let mut triangles = Vec::with_capacity(2 * n);
        let mut offsets = Vec::with_capacity(2 * n);
        let mut kept_planar = Vec::with_capacity(2 * n);
        let mut torus_of_planar = vec![NONE; planar.triangles.len()];
        for (p, v) in planar.triangles.iter().enumerate() {
            if v.iter().any(|&x| x >= real) {
                continue;
            }
            let pts = [
                planar.points[v[0] as usize],
                planar.points[v[1] as usize],
                planar.points[v[2] as usize],
            ];
            let mut anchor = 0;
            for k in 1..3 {
                let (p, q) = (pts[k], pts[anchor]);
                if p[0] < q[0] || (p[0] == q[0] && p[1] < q[1]) {
                    anchor = k;
                }
            }
            if origin[v[anchor] as usize].1 != [0, 0] {
                continue;
            }
            let (centre, radius) = circumcircle(pts[0], pts[1], pts[2]);
            if !(centre[0] - radius >= safe_lo[0]
                && centre[1] - radius >= safe_lo[1]
                && centre[0] + radius <= safe_hi[0]
                && centre[1] + radius <= safe_hi[1])
            {
                return Ok(None);
            }
            let base = origin[v[0] as usize].1;
            torus_of_planar[p] = triangles.len() as u32;
            kept_planar.push(p as u32);
            triangles.push([
                origin[v[0] as usize].0,
                origin[v[1] as usize].0,
                origin[v[2] as usize].0,
            ]);
            offsets.push([
                [0, 0],
                sub_offset(origin[v[1] as usize].1, base),
                sub_offset(origin[v[2] as usize].1, base),
            ]);
        }
        if triangles.len() != 2 * n {
            return Ok(None);
        }
        // Neighbours that are themselves kept are read off the planar
        // adjacency; the rest (along the box boundary, O(sqrt N)) are left
        // for `link_adjacency` to find through the periodic images.
        let known = kept_planar
            .iter()
            .map(|&p| {
                let mut row = [NONE; 3];
                for (k, slot) in row.iter_mut().enumerate() {
                    let q = planar.adjacency[p as usize][k];
                    if q != NONE && torus_of_planar[q as usize] != NONE {
                        let j = (0..3)
                            .find(|&j| planar.adjacency[q as usize][j] == p)
                            .expect("planar adjacency is symmetric");
                        *slot = pack(torus_of_planar[q as usize], j);
                    }
                }
                row
            })
            .collect();
        Ok(Some((triangles, offsets, known)))
    }

    /// Complete the adjacency `known` (entries `NONE` are unknown) by pairing
    /// the remaining half-edges with their twins through a per-cell list of
    /// corners. Returns false if some edge has no unique twin.
    fn link_adjacency(&mut self, known: Vec<[u32; 3]>) -> bool {
        let n = self.positions.len();
        let nt = self.triangles.len();
        let mut start = vec![0u32; n + 1];
        for v in &self.triangles {
            for &c in v {
                start[c as usize + 1] += 1;
            }
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut corners = vec![0u32; 3 * nt];
        for (t, v) in self.triangles.iter().enumerate() {
            for (k, &c) in v.iter().enumerate() {
                corners[fill[c as usize] as usize] = pack(t as u32, k);
                fill[c as usize] += 1;
            }
        }
        self.adjacency = known;
        for t in 0..nt {
            for k in 0..3 {
                if self.adjacency[t][k] != NONE {
                    continue;
                }
                let (ka, kb) = (next(k), prev(k));
                let a = self.triangles[t][ka];
                let b = self.triangles[t][kb];
                let rel = sub_offset(self.offsets[t][kb], self.offsets[t][ka]);
                let mut twin = NONE;
                for &packed in &corners[start[a as usize] as usize..start[a as usize + 1] as usize]
                {
                    let (t2, j) = unpack(packed);
                    let m = prev(j);
                    let v2 = &self.triangles[t2 as usize];
                    let o2 = &self.offsets[t2 as usize];
                    if v2[m] == b && sub_offset(o2[j], o2[m]) == [-rel[0], -rel[1]] {
                        if twin != NONE {
                            return false;
                        }
                        twin = pack(t2, next(j));
                    }
                }
                if twin == NONE {
                    return false;
                }
                self.adjacency[t][k] = twin;
            }
        }
        self.vertex_corner = (0..n).map(|i| corners[start[i] as usize]).collect();
        true
    }

    /// Walk each cell's corners counter-clockwise into [`CellFans`], giving
    /// every row [`FAN_HEADROOM`] spare slots.
    fn rebuild_fans(&mut self) -> Result<(), GeometryError> {
        self.rebuild_fans_in_order(None)
    }

    /// [`Self::rebuild_fans`], walking the cells in `visit` order if given
    /// (a permutation of the cells), else in index order. Cells given in an
    /// order unrelated to space (random points from a user) have their
    /// triangles, numbered along the Hilbert curve, scattered through memory:
    /// walked along the curve instead, each fan reads triangles next to the
    /// last one's. At N = 1e6 random points this pass took 0.55 us per cell
    /// in index order (a fifth of the build; 0.06 us at N = 1000).
    fn rebuild_fans_in_order(&mut self, visit: Option<&[u32]>) -> Result<(), GeometryError> {
        let n = self.positions.len();
        let nt = self.triangles.len();
        let fans = &mut self.fans;
        fans.len.clear();
        fans.len.resize(n, 0);
        for v in &self.triangles {
            for &c in v {
                fans.len[c as usize] += 1;
            }
        }
        fans.start.clear();
        fans.capacity.clear();
        let mut slots = 0usize;
        for &len in &fans.len {
            fans.start.push(slots as u32);
            fans.capacity.push(row_capacity(len));
            slots += row_capacity(len) as usize;
        }
        if u32::try_from(slots).is_err() {
            return Err(GeometryError::Internal(format!(
                "{slots} fan slots do not fit 32-bit indices"
            )));
        }
        fans.dead_slots = 0;
        fans.corners.clear();
        fans.corners.resize(slots, CellFans::UNUSED);
        fans.slot_of_corner.clear();
        fans.slot_of_corner.resize(nt, [0; 3]);
        fans.cell_of_slot.clear();
        fans.cell_of_slot.resize(slots, 0);
        self.slot_values.resize(slots, [0.0; 2]);
        // Walk every cell's fan into its own row (rows are disjoint, so cells
        // run on all threads), then index the corners.
        let (start, capacity, len) = (&fans.start, &fans.capacity, &fans.len);
        let (vertex_corner, adjacency) = (&self.vertex_corner, &self.adjacency);
        let corners = DisjointSlices::new(&mut fans.corners);
        let cells = DisjointSlices::new(&mut fans.cell_of_slot);
        let vertices = DisjointSlices::new(&mut self.slot_values);
        let coords = &self.coords;
        let walk = |i: usize| -> Result<(), GeometryError> {
            let begin = start[i] as usize;
            let end = begin + capacity[i] as usize;
            // SAFETY: the rows just laid out, one per cell, are disjoint.
            let (row, owner, vertices) = unsafe {
                (
                    corners.range(begin, end),
                    cells.range(begin, end),
                    vertices.range(begin, end),
                )
            };
            owner.fill(i as u32);
            match walk_fan(vertex_corner[i], adjacency, row) {
                Some(found) if found == len[i] as usize => {
                    copy_row_vertices(&row[..found], coords, vertices);
                    Ok(())
                }
                Some(_) => Err(GeometryError::Internal(format!(
                    "the corner fan of cell {i} closes early"
                ))),
                None => Err(GeometryError::Internal(format!(
                    "the corner fan of cell {i} does not close"
                ))),
            }
        };
        // Along the curve the per-cell arrays are read in an order the
        // hardware does not foresee: load them a few cells ahead.
        let ahead = visit.filter(|_| prefetch_pays(n));
        let visit_at = |j: usize| {
            if let Some(&next) = ahead.and_then(|order| order.get(j + FAN_PREFETCH_CELLS)) {
                let next = next as usize;
                prefetch(&start[next]);
                prefetch(&capacity[next]);
                prefetch(&len[next]);
                prefetch(&vertex_corner[next]);
            }
            walk(visit.map_or(j, |order| order[j] as usize))
        };
        if parallel(n) {
            (0..n)
                .into_par_iter()
                .with_min_len(PARALLEL_GRAIN / 8)
                .try_for_each(visit_at)?;
        } else {
            (0..n).try_for_each(visit_at)?;
        }
        for (slot, &packed) in fans.corners.iter().enumerate() {
            if packed != CellFans::UNUSED {
                let (t, k) = unpack(packed);
                fans.slot_of_corner[t as usize][k] = slot as u32;
            }
        }
        self.slots_hold_vertices = true;
        Ok(())
    }

    /// Bring the fans up to date after the flips of one update: re-walk the
    /// rows of the cells the flips touched, moving a row that no longer fits
    /// its capacity to the end; rebuild all rows if most cells were touched
    /// or moved rows left too many slots behind.
    ///
    /// Moving instead of rebuilding matters for large systems: with a few
    /// hundred flips per step some row overflows nearly every step, and a
    /// rebuild walks every fan (measured at N = 262144: about 8% of a step).
    /// Where a row lies does not change any result, only which slots hold it.
    fn refresh_fans_after_flips(&mut self) -> Result<(), GeometryError> {
        let n = self.positions.len();
        self.cell_stamp.resize(n, 0);
        let stamp = self.next_stamp();
        self.marked.clear();
        for f in &self.flips {
            for c in [f.lost[0], f.lost[1], f.gained[0], f.gained[1]] {
                if c != NO_CELL && self.cell_stamp[c as usize] != stamp {
                    self.cell_stamp[c as usize] = stamp;
                    self.marked.push(c);
                }
            }
        }
        if 4 * self.marked.len() > n {
            return self.rebuild_fans();
        }
        for m in 0..self.marked.len() {
            let i = self.marked[m] as usize;
            let fans = &mut self.fans;
            let begin = fans.start[i] as usize;
            let end = begin + fans.capacity[i] as usize;
            let row = &mut fans.corners[begin..end];
            let Some(found) = walk_fan(self.vertex_corner[i], &self.adjacency, row) else {
                self.move_fan_row(i)?;
                if self.fans.dead_slots * FAN_DEAD_FRACTION > self.fans.corners.len() {
                    return self.rebuild_fans();
                }
                continue;
            };
            row[found..].fill(CellFans::UNUSED);
            fans.len[i] = found as u32;
            for (slot, &packed) in fans.corners[begin..begin + found].iter().enumerate() {
                let (t, k) = unpack(packed);
                fans.slot_of_corner[t as usize][k] = (begin + slot) as u32;
            }
            let used = begin..begin + found;
            copy_row_vertices(
                &fans.corners[used.clone()],
                &self.coords,
                &mut self.slot_values[used],
            );
        }
        Ok(())
    }

    /// Walk cell `i`'s fan, which outgrew its row, into a new row with
    /// [`FAN_HEADROOM`] spare slots at the end of the fans; its old slots
    /// become unused. Sets its length and its corners' slots.
    fn move_fan_row(&mut self, i: usize) -> Result<(), GeometryError> {
        let fans = &mut self.fans;
        let old = fans.start[i] as usize..(fans.start[i] + fans.capacity[i]) as usize;
        // A fan cannot hold more corners than there are.
        let limit = 3 * self.triangles.len();
        let mut capacity = 2 * old.len().max(4);
        let found = loop {
            fans.corners.truncate(fans.cell_of_slot.len());
            let begin = fans.corners.len();
            fans.corners.resize(begin + capacity, CellFans::UNUSED);
            match walk_fan(
                self.vertex_corner[i],
                &self.adjacency,
                &mut fans.corners[begin..],
            ) {
                Some(found) => break found,
                None if capacity < limit => capacity *= 2,
                None => {
                    fans.corners.truncate(begin);
                    return Err(GeometryError::Internal(format!(
                        "the corner fan of cell {i} does not close"
                    )));
                }
            }
        };
        let begin = fans.cell_of_slot.len();
        let capacity = row_capacity(found as u32) as usize;
        if u32::try_from(begin + capacity).is_err() {
            return Err(GeometryError::Internal(format!(
                "{} fan slots do not fit 32-bit indices",
                begin + capacity
            )));
        }
        // The walk's scratch may be shorter than the row (a fan of 7 in
        // a scratch of 8 takes 9 slots) or longer.
        fans.corners.resize(begin + capacity, CellFans::UNUSED);
        fans.corners[begin + found..].fill(CellFans::UNUSED);
        fans.cell_of_slot.resize(begin + capacity, i as u32);
        self.slot_values.resize(begin + capacity, [0.0; 2]);
        let used = begin..begin + found;
        copy_row_vertices(
            &fans.corners[used.clone()],
            &self.coords,
            &mut self.slot_values[used],
        );
        fans.corners[old.clone()].fill(CellFans::UNUSED);
        fans.dead_slots += old.len();
        fans.start[i] = begin as u32;
        fans.capacity[i] = capacity as u32;
        fans.len[i] = found as u32;
        for slot in begin..begin + found {
            let (t, k) = unpack(fans.corners[slot]);
            fans.slot_of_corner[t as usize][k] = slot as u32;
        }
        Ok(())
    }

    /// Move every point by `displacements` and restore the Delaunay property.
    ///
    /// Positions are rounded to the exact grid and wrapped into the box. When a
    /// point is wrapped, `image_shifts[i]` (if given) is incremented by the
    /// number of box lengths it crossed, so unwrapped trajectories stay exact.
    /// Every edge flip is recorded (see [`Self::last_flips`]). If the full move
    /// would invert a triangle, the move is split into sub-steps, each followed
    /// by flips; only if that fails is the triangulation rebuilt.
    ///
    /// Errors: wrong length; a displacement that is not finite or not smaller
    /// than half the shorter box side (a sign of a blown-up run).
    pub fn displace(
        &mut self,
        displacements: &[[f64; 2]],
        image_shifts: Option<&mut [[i32; 2]]>,
    ) -> Result<UpdateReport, GeometryError> {
        self.check_lengths(displacements.len(), image_shifts.as_deref())?;
        let max_step = self.max_step();
        // The first round reads the caller's moves directly; `remaining` holds
        // what is left of them from the first commit (or inversion) on.
        let fine = self.fill_candidate(Some(displacements), Some(max_step));
        self.settle(displacements, fine, max_step, image_shifts)
    }

    /// [`Self::displace`], the moves being written by `moves` as the
    /// candidate positions are formed: `moves(start, chunk, state, slots)`
    /// fills `chunk`, the moves of points `start..start + chunk.len()`, of
    /// `displacements`, and may update their entries `state` of
    /// `companion` (per-point state of the caller's, such as orientations).
    /// `slots` are the triangulation's fans before the move with what their
    /// slots hold ([`Self::fan_slots`]), for moves made of values the caller
    /// wrote there (such as the forces that the corners of a cell's
    /// triangles exert on it). It runs on rayon's
    /// pool, in chunks whose starts are multiples of 8, when the system is
    /// large enough. One pass over the points instead of two, each chunk
    /// read back while it is in cache.
    ///
    /// A move of `max_move` or more in a coordinate (or not finite) is
    /// refused as [`GeometryError::BadDisplacement`] before any point
    /// moves; `max_move` is capped at half the shorter box side.
    pub fn displace_with<B: Send, M: Fn(usize, &mut [[f64; 2]], &mut [B], FanSlots<'_>) + Sync>(
        &mut self,
        displacements: &mut [[f64; 2]],
        companion: &mut [B],
        max_move: f64,
        moves: M,
        image_shifts: Option<&mut [[i32; 2]]>,
    ) -> Result<UpdateReport, GeometryError> {
        self.check_lengths(displacements.len(), image_shifts.as_deref())?;
        self.check_lengths(companion.len(), None)?;
        let limit = self.max_step().min(max_move);
        let b = self.periodic_box;
        let n = self.positions.len();
        self.candidate.resize(n, [0.0; 2]);
        self.outside_blocks
            .resize(n.div_ceil(PARALLEL_GRAIN), false);
        let slots = FanSlots::new(&self.fans, &self.slot_values);
        let positions = &self.positions;
        let fill = |start: usize,
                    (moved, state): (&mut [[f64; 2]], &mut [B]),
                    (candidate, outside): (&mut [_], &mut [bool])| {
            moves(start, moved, state, slots);
            let end = start + candidate.len();
            candidates_of(&b, &positions[start..end], moved, candidate, limit, outside)
        };
        let fine = if parallel(n) {
            displacements
                .par_chunks_mut(PARALLEL_GRAIN)
                .zip(companion.par_chunks_mut(PARALLEL_GRAIN))
                .zip(self.candidate.par_chunks_mut(PARALLEL_GRAIN))
                .zip(self.outside_blocks.par_chunks_mut(1))
                .enumerate()
                .map(|(k, ((moved, candidate), outside))| {
                    fill(k * PARALLEL_GRAIN, moved, (candidate, outside))
                })
                .reduce(|| true, |a, b| a & b)
        } else {
            let whole = (&mut self.candidate[..], &mut self.outside_blocks[..]);
            fill(0, (&mut *displacements, companion), whole)
        };
        self.settle(displacements, fine, limit, image_shifts)
    }

    /// An error unless there are `moves` displacements and, if given, as
    /// many image shifts as points.
    fn check_lengths(
        &self,
        moves: usize,
        image_shifts: Option<&[[i32; 2]]>,
    ) -> Result<(), GeometryError> {
        let n = self.positions.len();
        for got in [Some(moves), image_shifts.map(<[_]>::len)]
            .into_iter()
            .flatten()
        {
            if got != n {
                return Err(GeometryError::LengthMismatch { expected: n, got });
            }
        }
        Ok(())
    }

    /// The largest move a point may make in one update, in each
    /// coordinate (exclusive): half the shorter box side.
    fn max_step(&self) -> f64 {
        0.5 * self.periodic_box.lx().min(self.periodic_box.ly())
    }

    /// The rest of an update whose candidate positions are filled: `fine`
    /// says whether every move passed the check against `limit` (else the
    /// first that did not is named in the error, and nothing moves).
    fn settle(
        &mut self,
        displacements: &[[f64; 2]],
        fine: bool,
        limit: f64,
        mut image_shifts: Option<&mut [[i32; 2]]>,
    ) -> Result<UpdateReport, GeometryError> {
        let n = self.positions.len();
        if !fine {
            let Some(index) = displacements
                .iter()
                .position(|d| !(d[0].abs() < limit && d[1].abs() < limit))
            else {
                return Err(GeometryError::Internal(
                    "the candidate pass refused a move that the scan finds valid".into(),
                ));
            };
            let d = displacements[index];
            return Err(GeometryError::BadDisplacement {
                index,
                dx: d[0],
                dy: d[1],
            });
        }
        self.flips.clear();
        let mut report = UpdateReport::default();
        let mut remaining_live = false;
        let n_triangles = self.triangles.len();
        self.cell_stamp.resize(n, 0);
        self.triangle_stamp.resize(n_triangles, 0);
        let mut rounds = 0usize;
        loop {
            rounds += 1;
            if rounds > 64 {
                self.rebuild_at_remaining(&mut image_shifts)?;
                report.rebuilt = true;
                break;
            }
            // A later round moves only the cells whose moves were cut short
            // (and, by a grid step, a few whose rounding left a residue): then
            // only they are committed and only the triangles around them are
            // oriented and swept, with the same results as full passes, since
            // every other triangle keeps its corners.
            let mut local = false;
            if rounds > 1 {
                self.fill_candidate(None, None);
                self.collect_moving();
                local = self.local_rounds && self.moving.len() * LOCAL_ROUND_FRACTION < n;
            }
            if local {
                self.local_rounds_taken += 1;
                self.orient_around_moving();
            } else {
                self.orient_all_with_candidate();
            }
            // Local repair: a cell of an inverted triangle takes only half of its
            // remaining move (then a quarter, ...) until every triangle is
            // positive; only triangles around those cells are re-checked.
            let deferred = !self.inverted.is_empty();
            if deferred {
                self.level.clear();
                self.level.resize(n, 0);
                if !remaining_live {
                    self.remaining.clear();
                    self.remaining.extend_from_slice(displacements);
                    remaining_live = true;
                }
            }
            let mut give_up = false;
            while !self.inverted.is_empty() && !give_up {
                report.substeps += 1;
                let stamp = self.next_stamp();
                self.marked.clear();
                for &t in &self.inverted {
                    for &c in &self.triangles[t as usize] {
                        let c = c as usize;
                        if self.cell_stamp[c] != stamp {
                            self.cell_stamp[c] = stamp;
                            self.level[c] += 1;
                            give_up |= self.level[c] > 48;
                            let f = 0.5f64.powi(self.level[c] as i32);
                            let (p, d) = (self.positions[c], self.remaining[c]);
                            self.candidate[c] = [
                                self.periodic_box.snap(p[0] + d[0] * f),
                                self.periodic_box.snap(p[1] + d[1] * f),
                            ];
                            self.marked.push(c as u32);
                        }
                    }
                }
                self.inverted.clear();
                triangles_around(
                    &self.marked,
                    (&self.vertex_corner, &self.adjacency),
                    (&mut self.triangle_stamp, stamp),
                    false,
                    &mut self.around,
                );
                for a in 0..self.around.len() {
                    let t = self.around[a];
                    if !self.orient_with_candidate(t as usize) {
                        self.inverted.push(t);
                    }
                }
            }
            if give_up {
                self.rebuild_at_remaining(&mut image_shifts)?;
                report.rebuilt = true;
                break;
            }
            // The first round with every move whole: the caller's moves.
            let whole_moves = !remaining_live;
            if local {
                // The repair may have cut some of these moves to nothing
                // (it cannot start one).
                self.collect_moving();
                self.commit_moving(&mut image_shifts);
            } else if whole_moves && self.exchange_commits {
                // The common case.
                self.commit_by_exchange(&mut image_shifts);
            } else {
                if whole_moves {
                    // What is left of the caller's moves, as in later rounds.
                    self.remaining.clear();
                    self.remaining.extend_from_slice(displacements);
                }
                self.commit_candidate(&mut image_shifts);
            }
            remaining_live = true;
            match self.restore_delaunay(&mut report.flips, local) {
                FlipOutcome::Delaunay => {}
                FlipOutcome::NeedsRebuild => {
                    if whole_moves && self.exchange_commits {
                        self.form_remaining(displacements);
                    }
                    self.rebuild_at_remaining(&mut image_shifts)?;
                    report.rebuilt = true;
                    break;
                }
            }
            if !deferred {
                break;
            }
        }
        if report.flips > 0 && !report.rebuilt {
            self.refresh_fans_after_flips()?;
        }
        self.counters.flips += report.flips as u64;
        self.counters.substeps += report.substeps as u64;
        self.counters.rebuilds += u64::from(report.rebuilt);
        // Every path to here swept every triangle in its first round, or
        // rebuilt the fans: each slot in use holds its vertex again.
        self.slots_hold_vertices = true;
        Ok(report)
    }

    /// Candidate positions `snap(position + move)`, the moves being
    /// `caller_moves` or else `remaining`. With `max_step`, also whether
    /// every move is finite and below it in each coordinate (else `true`).
    fn fill_candidate(&mut self, caller_moves: Option<&[[f64; 2]]>, max_step: Option<f64>) -> bool {
        let b = self.periodic_box;
        let n = self.positions.len();
        self.candidate.resize(n, [0.0; 2]);
        self.outside_blocks
            .resize(n.div_ceil(PARALLEL_GRAIN), false);
        let moves = caller_moves.unwrap_or(&self.remaining);
        let positions = &self.positions;
        let limit = max_step.unwrap_or(f64::INFINITY);
        // One call per chunk, so the loop inlines (a closure per cell did not).
        let fill = |start: usize, candidate: &mut [[f64; 2]], outside: &mut [bool]| {
            let end = start + candidate.len();
            let (positions, moves) = (&positions[start..end], &moves[start..end]);
            candidates_of(&b, positions, moves, candidate, limit, outside)
        };
        let too_large = if parallel(n) {
            !self
                .candidate
                .par_chunks_mut(PARALLEL_GRAIN)
                .zip(self.outside_blocks.par_chunks_mut(1))
                .enumerate()
                .map(|(k, (chunk, outside))| fill(k * PARALLEL_GRAIN, chunk, outside))
                .reduce(|| true, |a, b| a & b)
        } else {
            !fill(0, &mut self.candidate, &mut self.outside_blocks)
        };
        max_step.is_none() || !too_large
    }

    /// Store every triangle's corner coordinates at the candidate positions
    /// and list the triangles that are not strictly counter-clockwise.
    fn orient_all_with_candidate(&mut self) {
        let b = self.periodic_box;
        let nt = self.triangles.len();
        self.flags.resize(3 * nt, 0);
        let pass = OrientPass {
            triangles: &self.triangles,
            offsets: &self.offsets,
            candidate: &self.candidate,
            periodic_box: b,
        };
        let any_inverted = AtomicBool::new(false);
        let wide = wide_lanes();
        let (coords, flags) = (&mut self.coords, &mut self.flags[..nt]);
        // Every pass of an update decides by the cell count, so a step runs
        // wholly on one thread or wholly on all: mixing hands the arrays
        // between cores each pass (measured slower at N = 4096).
        if parallel(self.positions.len()) {
            coords
                .par_chunks_mut(TRIANGLE_CHUNK)
                .zip(flags.par_chunks_mut(TRIANGLE_CHUNK))
                .enumerate()
                .for_each(|(c, (coords, flags))| {
                    if pass.run(c * TRIANGLE_CHUNK, coords, flags, wide) {
                        any_inverted.store(true, Ordering::Relaxed);
                    }
                });
        } else if pass.run(0, coords, flags, wide) {
            any_inverted.store(true, Ordering::Relaxed);
        }
        self.inverted.clear();
        if any_inverted.into_inner() {
            for (t, &flag) in self.flags[..nt].iter().enumerate() {
                if flag != 0 {
                    self.inverted.push(t as u32);
                }
            }
        }
    }

    /// Refresh triangle `t`'s coordinates at the candidate positions; whether
    /// it is strictly counter-clockwise.
    fn orient_with_candidate(&mut self, t: usize) -> bool {
        let b = self.periodic_box;
        let (v, o) = (self.triangles[t], self.offsets[t]);
        let a = self.candidate[v[0] as usize];
        let p = b.shifted(self.candidate[v[1] as usize], o[1]);
        let q = b.shifted(self.candidate[v[2] as usize], o[2]);
        self.coords[t] = [a, p, q];
        orient2d(a, p, q) > 0.0
    }

    fn refresh_coordinates(&mut self) {
        let b = self.periodic_box;
        self.coords.clear();
        for (v, o) in self.triangles.iter().zip(&self.offsets) {
            self.coords.push([
                self.positions[v[0] as usize],
                b.shifted(self.positions[v[1] as usize], o[1]),
                b.shifted(self.positions[v[2] as usize], o[2]),
            ]);
        }
    }

    /// Adopt the candidate positions, wrap them, and fix the offsets of the
    /// triangles around every wrapped point. `remaining` becomes what is
    /// left of itself.
    fn commit_candidate(&mut self, image_shifts: &mut Option<&mut [[i32; 2]]>) {
        let b = self.periodic_box;
        let n = self.positions.len();
        self.wraps.resize(n, [0; 2]);
        self.remaining.resize(n, [0.0; 2]);
        // A map over cells, one call per chunk so that the loop inlines; the
        // rare wraps are applied serially after.
        let candidate = &self.candidate;
        let commit = |start: usize, ((positions, remaining), wraps): CommitChunk<'_>| {
            let end = start + positions.len();
            let cells = positions
                .iter_mut()
                .zip(remaining.iter_mut())
                .zip(wraps.iter_mut())
                .zip(&candidate[start..end]);
            let mut wrapped = false;
            for (((position, remaining), wrap), c) in cells {
                let left = *remaining;
                *wrap = commit_cell(&b, position, remaining, *c, left);
                wrapped |= *wrap != [0, 0];
            }
            wrapped
        };
        let any_wrap = if parallel(n) {
            self.positions
                .par_chunks_mut(PARALLEL_GRAIN)
                .zip(self.remaining.par_chunks_mut(PARALLEL_GRAIN))
                .zip(self.wraps.par_chunks_mut(PARALLEL_GRAIN))
                .enumerate()
                .map(|(k, chunk)| commit(k * PARALLEL_GRAIN, chunk))
                .reduce(|| false, |a, b| a | b)
        } else {
            let whole = (
                (&mut self.positions[..], &mut self.remaining[..]),
                &mut self.wraps[..],
            );
            commit(0, whole)
        };
        if !any_wrap {
            return;
        }
        for i in 0..n {
            let shift = self.wraps[i];
            if shift != [0, 0] {
                if let Some(shifts) = image_shifts.as_deref_mut() {
                    shifts[i] = add_offset(shifts[i], shift);
                }
                self.shift_cell_offsets(i, shift);
            }
        }
    }

    /// [`Self::commit_candidate`] for the first round of an update, whose
    /// candidates are the caller's whole moves: the candidates become the
    /// positions by exchanging the two arrays, which leaves the old
    /// positions in `candidate`; only the blocks where a candidate left the
    /// box are searched for the points to wrap, in index order as the full
    /// commit wraps them. `remaining` is formed only if it is needed
    /// ([`Self::form_remaining`]); the wrapped cells' part of it is kept in
    /// `wrapped`, their unwrapped candidates being gone. The same positions,
    /// offsets, image shifts and (once formed) `remaining` as the full
    /// commit, without its pass over every cell.
    fn commit_by_exchange(&mut self, image_shifts: &mut Option<&mut [[i32; 2]]>) {
        std::mem::swap(&mut self.positions, &mut self.candidate);
        self.wrapped.clear();
        let (b, n) = (self.periodic_box, self.positions.len());
        for block in 0..self.outside_blocks.len() {
            if !self.outside_blocks[block] {
                continue;
            }
            let start = block * PARALLEL_GRAIN;
            for i in start..(start + PARALLEL_GRAIN).min(n) {
                let c = self.positions[i];
                if b.contains(c) {
                    continue;
                }
                // What `commit_cell` leaves of a whole move `d`: d - (c - p).
                // Formed from `d` later, when `remaining` is needed.
                let old = self.candidate[i];
                let shift;
                (self.positions[i], shift) = b.wrap_grid_point(c);
                self.wrapped
                    .push((i as u32, [c[0] - old[0], c[1] - old[1]]));
                if shift != [0, 0] {
                    if let Some(shifts) = image_shifts.as_deref_mut() {
                        shifts[i] = add_offset(shifts[i], shift);
                    }
                    self.shift_cell_offsets(i, shift);
                }
            }
        }
    }

    /// `remaining` after [`Self::commit_by_exchange`] of the moves
    /// `displacements`, bit for bit as [`commit_cell`] forms it:
    /// `d - (c - p)`, with `c` the candidate (now the position, or kept in
    /// `wrapped`) and `p` the old position (now in `candidate`).
    fn form_remaining(&mut self, displacements: &[[f64; 2]]) {
        let n = self.positions.len();
        self.remaining.resize(n, [0.0; 2]);
        for i in 0..n {
            let (d, c, p) = (displacements[i], self.positions[i], self.candidate[i]);
            self.remaining[i] = [d[0] - (c[0] - p[0]), d[1] - (c[1] - p[1])];
        }
        for &(i, moved) in &self.wrapped {
            let d = displacements[i as usize];
            self.remaining[i as usize] = [d[0] - moved[0], d[1] - moved[1]];
        }
    }

    /// [`Self::commit_candidate`] for the cells `moving` only (a later round
    /// of an update: every other cell's candidate is its position, for
    /// which a commit changes nothing), in the same order.
    fn commit_moving(&mut self, image_shifts: &mut Option<&mut [[i32; 2]]>) {
        let b = self.periodic_box;
        for m in 0..self.moving.len() {
            let i = self.moving[m] as usize;
            let left = self.remaining[i];
            let shift = commit_cell(
                &b,
                &mut self.positions[i],
                &mut self.remaining[i],
                self.candidate[i],
                left,
            );
            if shift != [0, 0] {
                if let Some(shifts) = image_shifts.as_deref_mut() {
                    shifts[i] = add_offset(shifts[i], shift);
                }
                self.shift_cell_offsets(i, shift);
            }
        }
    }

    /// A stamp no cell or triangle holds yet, for the scans that mark what
    /// they have seen in `cell_stamp` and `triangle_stamp`. When the counter
    /// wraps (after 2^32 scans, days of stepping a small system), both marks
    /// are cleared, so that no stale mark can equal the new stamp.
    fn next_stamp(&mut self) -> u32 {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.cell_stamp.fill(0);
            self.triangle_stamp.fill(0);
            self.stamp = 1;
        }
        self.stamp
    }

    /// The cells whose candidate position is not their position, bit for
    /// bit, in index order, into `moving`.
    fn collect_moving(&mut self) {
        self.moving.clear();
        let bits = |p: &[f64; 2]| p.map(f64::to_bits);
        for (i, (c, p)) in self.candidate.iter().zip(&self.positions).enumerate() {
            if bits(c) != bits(p) {
                self.moving.push(i as u32);
            }
        }
    }

    /// The triangles with a corner at a cell of `moving`, each once, into
    /// `around`; with `and_twins`, also their edge neighbours.
    fn collect_around_moving(&mut self, and_twins: bool) {
        let stamp = self.next_stamp();
        triangles_around(
            &self.moving,
            (&self.vertex_corner, &self.adjacency),
            (&mut self.triangle_stamp, stamp),
            and_twins,
            &mut self.around,
        );
    }

    /// [`Self::orient_all_with_candidate`] for the triangles around the
    /// cells of `moving` only: the others keep their corners, and their
    /// stored coordinates, a lattice translate at most of what a full pass
    /// would store (when a corner was wrapped, or a flip kept a corner in
    /// the old triangle's frame), give the same differences bit for bit, as
    /// all grid coordinates are exact.
    fn orient_around_moving(&mut self) {
        self.collect_around_moving(false);
        self.inverted.clear();
        for a in 0..self.around.len() {
            let t = self.around[a];
            if !self.orient_with_candidate(t as usize) {
                self.inverted.push(t);
            }
        }
        // In triangle order, as the full pass lists them.
        self.inverted.sort_unstable();
    }

    /// Cell `i` was moved by `-shift` box lengths: add `shift` to its offset in
    /// every triangle around it so no triangle's geometry changes.
    fn shift_cell_offsets(&mut self, i: usize, shift: [i32; 2]) {
        let first = self.vertex_corner[i];
        let mut current = first;
        loop {
            let (t, k) = unpack(current);
            let t = t as usize;
            self.offsets[t][k] = add_offset(self.offsets[t][k], shift);
            if k == 0 {
                let base = self.offsets[t][0];
                for corner in self.offsets[t].iter_mut() {
                    *corner = sub_offset(*corner, base);
                }
            }
            let (t2, k2) = unpack(self.adjacency[t][next(k)]);
            current = pack(t2, next(k2));
            if current == first {
                break;
            }
        }
    }

    fn rebuild_at_remaining(
        &mut self,
        image_shifts: &mut Option<&mut [[i32; 2]]>,
    ) -> Result<(), GeometryError> {
        let before = self.edge_set();
        let b = self.periodic_box;
        for i in 0..self.positions.len() {
            let p = self.positions[i];
            let d = self.remaining[i];
            let (wrapped, shift) = b.wrap([p[0] + d[0], p[1] + d[1]]);
            self.positions[i] = wrapped;
            if let Some(shifts) = image_shifts.as_deref_mut() {
                shifts[i] = add_offset(shifts[i], shift);
            }
            self.remaining[i] = [0.0, 0.0];
        }
        self.rebuild_topology()?;
        let after = self.edge_set();
        self.flips.retain(|_| false);
        for e in before.difference(&after) {
            self.flips.push(EdgeFlip {
                lost: [e.0, e.1],
                gained: [NO_CELL; 2],
            });
        }
        for e in after.difference(&before) {
            self.flips.push(EdgeFlip {
                lost: [NO_CELL; 2],
                gained: [e.0, e.1],
            });
        }
        Ok(())
    }

    /// Every undirected edge once, as `(a, b, offset of b from a)` in its
    /// canonical (smaller) orientation.
    fn edge_set(&self) -> std::collections::BTreeSet<(u32, u32, i32, i32)> {
        let mut set = std::collections::BTreeSet::new();
        for (t, v) in self.triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (v[next(k)], v[prev(k)]);
                let d = sub_offset(self.offsets[t][prev(k)], self.offsets[t][next(k)]);
                set.insert((a, b, d[0], d[1]).min((b, a, -d[0], -d[1])));
            }
        }
        set
    }

    /// The corner opposite edge `k` of `t`, the edge itself, and the far apex
    /// across it, all in `t`'s coordinate frame: `(r, p, q, s)`.
    #[inline]
    fn quad(&self, t: usize, k: usize, t2: usize, k2: usize) -> [[f64; 2]; 4] {
        quad_points(&self.coords, t, k, t2, k2)
    }

    #[inline]
    fn edge_is_illegal(&self, t: usize, k: usize) -> bool {
        edge_illegal(&self.coords, &self.adjacency, t, k)
    }

    /// Lawson's flip algorithm with exact perturbed incircle tests.
    ///
    /// With `local`, only the cells of `moving` moved since the last call,
    /// which left every edge locally Delaunay: then only the triangles
    /// around them and their neighbours (every edge with a moved point
    /// among its four) are swept, the other flags are clear, and the flips
    /// are the full sweep's, in the same order.
    fn restore_delaunay(&mut self, flips: &mut usize, local: bool) -> FlipOutcome {
        let nt = self.triangles.len();
        let cap = 20 * nt + 1000;
        let mut made = 0usize;
        self.stack.clear();
        // The first sweep's tests are read-only, one task per triangle, each
        // edge tested from its lower (triangle, corner) side: bit k of a
        // triangle's flag marks edge k illegal. Then flip in (triangle,
        // corner) order, re-testing, since earlier flips may have changed an
        // edge; edges they make illegal are stacked.
        self.edge_flags.resize(nt, 0);
        if local {
            self.collect_around_moving(true);
        }
        let any_illegal = AtomicBool::new(false);
        {
            let pass = SweepPass {
                coords: &self.coords,
                adjacency: &self.adjacency,
                prefetching: prefetch_pays(self.positions.len()),
                slot_of_corner: &self.fans.slot_of_corner,
                vertices: DisjointSlices::new(&mut self.slot_values),
            };
            let wide = wide_lanes();
            let flags = &mut self.edge_flags;
            if local {
                flags.fill(0);
                for &t in &self.around {
                    let bits = pass.triangle(t as usize);
                    flags[t as usize] = bits;
                    if bits != 0 {
                        any_illegal.store(true, Ordering::Relaxed);
                    }
                }
            } else if parallel(self.positions.len()) {
                flags
                    .par_chunks_mut(TRIANGLE_CHUNK)
                    .enumerate()
                    .for_each(|(c, flags)| {
                        if pass.run(c * TRIANGLE_CHUNK, flags, wide) {
                            any_illegal.store(true, Ordering::Relaxed);
                        }
                    });
            } else if pass.run(0, flags, wide) {
                any_illegal.store(true, Ordering::Relaxed);
            }
        }
        // Most steps flag nothing: then the serial scan is skipped.
        if any_illegal.into_inner() {
            // Eight flags at a time: at N = 2^20 a few thousand of two
            // million are set, and a byte-by-byte scan took a per cent of a
            // step. Only the sweep writes the flags.
            let mut t = 0;
            while t < nt {
                if t + 8 <= nt {
                    let word: [u8; 8] = self.edge_flags[t..t + 8].try_into().unwrap();
                    if u64::from_ne_bytes(word) == 0 {
                        t += 8;
                        continue;
                    }
                }
                let bits = self.edge_flags[t];
                for k in 0..3 {
                    if bits & (1 << k) != 0
                        && self.edge_is_illegal(t, k)
                        && !self.flip_edge(t, k, &mut made)
                    {
                        return FlipOutcome::NeedsRebuild;
                    }
                }
                t += 1;
            }
        }
        while let Some(packed) = self.stack.pop() {
            if made > cap {
                return FlipOutcome::NeedsRebuild;
            }
            let (t, k) = unpack(packed);
            if self.edge_is_illegal(t as usize, k) && !self.flip_edge(t as usize, k, &mut made) {
                return FlipOutcome::NeedsRebuild;
            }
        }
        *flips += made;
        FlipOutcome::Delaunay
    }

    /// Flip the edge opposite corner `k` of `t`. Returns false if the flip is
    /// not representable (a triangle adjacent to itself, possible only for a
    /// handful of points) or would not produce two positive triangles.
    fn flip_edge(&mut self, t: usize, k: usize, made: &mut usize) -> bool {
        let (t2u, k2) = unpack(self.adjacency[t][k]);
        let t2 = t2u as usize;
        if t2 == t {
            return false;
        }
        let outer = [
            self.adjacency[t][next(k)],
            self.adjacency[t][prev(k)],
            self.adjacency[t2][next(k2)],
            self.adjacency[t2][prev(k2)],
        ];
        if outer
            .iter()
            .any(|&x| unpack(x).0 as usize == t || unpack(x).0 as usize == t2)
        {
            return false;
        }
        let [r, p, q, s] = self.quad(t, k, t2, k2);
        if !(orient2d(r, p, s) > 0.0 && orient2d(r, s, q) > 0.0) {
            return false;
        }
        let v = self.triangles[t];
        let o = self.offsets[t];
        let frame = sub_offset(o[next(k)], self.offsets[t2][prev(k2)]);
        let s_offset = add_offset(self.offsets[t2][k2], frame);
        self.coords[t] = [r, p, s];
        self.coords[t2] = [r, s, q];
        let (cr, cp, cq) = (v[k], v[next(k)], v[prev(k)]);
        let cs = self.triangles[t2][k2];
        let (or, op, oq) = (o[k], o[next(k)], o[prev(k)]);
        let [a, bb, c, d] = outer;
        self.triangles[t] = [cr, cp, cs];
        self.offsets[t] = [[0, 0], sub_offset(op, or), sub_offset(s_offset, or)];
        self.adjacency[t] = [c, pack(t2 as u32, 2), bb];
        self.triangles[t2] = [cr, cs, cq];
        self.offsets[t2] = [[0, 0], sub_offset(s_offset, or), sub_offset(oq, or)];
        self.adjacency[t2] = [d, a, pack(t as u32, 1)];
        let relink = |adj: &mut Vec<[u32; 3]>, x: u32, to: u32| {
            let (nt, nk) = unpack(x);
            adj[nt as usize][nk] = to;
        };
        relink(&mut self.adjacency, a, pack(t2 as u32, 1));
        relink(&mut self.adjacency, bb, pack(t as u32, 2));
        relink(&mut self.adjacency, c, pack(t as u32, 0));
        relink(&mut self.adjacency, d, pack(t2 as u32, 0));
        self.vertex_corner[cr as usize] = pack(t as u32, 0);
        self.vertex_corner[cp as usize] = pack(t as u32, 1);
        self.vertex_corner[cs as usize] = pack(t as u32, 2);
        self.vertex_corner[cq as usize] = pack(t2 as u32, 2);
        self.flips.push(EdgeFlip {
            lost: [cp.min(cq), cp.max(cq)],
            gained: [cr.min(cs), cr.max(cs)],
        });
        *made += 1;
        self.stack.extend([
            pack(t as u32, 0),
            pack(t as u32, 2),
            pack(t2 as u32, 0),
            pack(t2 as u32, 1),
        ]);
        true
    }

    /// Check every structural invariant; returns a description of the first
    /// violation. Meant for tests and debugging (it costs O(N)).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.positions.len();
        let nt = self.triangles.len();
        if nt != 2 * n {
            return Err(format!("{nt} triangles for {n} points, expected {}", 2 * n));
        }
        let mut area = 0.0;
        for t in 0..nt {
            if self.offsets[t][0] != [0, 0] {
                return Err(format!("triangle {t}: corner 0 offset not zero"));
            }
            let (a, b, c) = (
                self.corner_position(t, 0),
                self.corner_position(t, 1),
                self.corner_position(t, 2),
            );
            let o = orient2d(a, b, c);
            let stored = self.coords[t];
            for k in 1..3 {
                let d = [stored[k][0] - stored[0][0], stored[k][1] - stored[0][1]];
                let e = self.corner_position(t, k);
                if d != [e[0] - a[0], e[1] - a[1]] {
                    return Err(format!("triangle {t}: stored coordinates are stale"));
                }
            }
            if o <= 0.0 {
                return Err(format!("triangle {t} is not counter-clockwise ({o})"));
            }
            area += 0.5 * o;
            for k in 0..3 {
                let (t2, k2) = unpack(self.adjacency[t][k]);
                let (t2, k2) = (t2 as usize, k2);
                if t2 >= nt {
                    return Err(format!("triangle {t} edge {k}: no neighbour"));
                }
                if self.adjacency[t2][k2] != pack(t as u32, k) {
                    return Err(format!("triangle {t} edge {k}: adjacency not symmetric"));
                }
                let (pa, pb) = (self.triangles[t][next(k)], self.triangles[t][prev(k)]);
                let (qa, qb) = (self.triangles[t2][next(k2)], self.triangles[t2][prev(k2)]);
                if pa != qb || pb != qa {
                    return Err(format!("triangle {t} edge {k}: twin has other cells"));
                }
                let rel = sub_offset(self.offsets[t][prev(k)], self.offsets[t][next(k)]);
                let rel2 = sub_offset(self.offsets[t2][next(k2)], self.offsets[t2][prev(k2)]);
                if rel != rel2 {
                    return Err(format!("triangle {t} edge {k}: twin offsets disagree"));
                }
                if self.edge_is_illegal(t, k) {
                    return Err(format!("triangle {t} edge {k} is not locally Delaunay"));
                }
            }
        }
        let expected = self.periodic_box.area();
        if (area - expected).abs() > 1e-9 * expected {
            return Err(format!("triangles cover {area}, box area {expected}"));
        }
        let f = &self.fans;
        if f.start.len() != n
            || f.capacity.len() != n
            || f.len.len() != n
            || f.cell_of_slot.len() != f.corners.len()
            || f.len.iter().map(|&l| l as usize).sum::<usize>() != 3 * nt
            || (0..n).any(|i| {
                f.len[i] > f.capacity[i]
                    || f.capacity[i] < CellFans::MIN_CAPACITY
                    || (f.start[i] + f.capacity[i]) as usize > f.corners.len()
                    || f.cell_of_slot[f.row(i)].iter().any(|&c| c as usize != i)
            })
        {
            return Err("fans do not cover every corner".into());
        }
        if self.slot_values.len() != f.corners.len() {
            return Err("fan vertex arrays do not match the slots".into());
        }
        for (slot, &packed) in f.corners.iter().enumerate() {
            // Values a caller wrote over the vertices are its own.
            if packed != CellFans::UNUSED && self.slots_hold_vertices {
                let (t, k) = unpack(packed);
                // Compared bit for bit: a degenerate triangle's vertex may be NaN.
                let stored = self.slot_values[slot].map(f64::to_bits);
                let frame = self
                    .coords
                    .get(t as usize)
                    .map(|c| CircumcentreFrame::of(c).0);
                if frame.map(|v| v.vertex_from[k].map(f64::to_bits)) != Some(stored) {
                    return Err(format!("fan slot {slot}: stale Voronoi vertex"));
                }
            }
        }
        for t in 0..nt {
            for k in 0..3 {
                let slot = f.slot_of_corner[t][k] as usize;
                if f.corners[slot] != pack(t as u32, k) {
                    return Err(format!("fan slot of triangle {t} corner {k} is stale"));
                }
                let c = self.triangles[t][k] as usize;
                if !f.row(c).contains(&slot) {
                    return Err(format!("triangle {t} corner {k} is in another cell's fan"));
                }
            }
        }
        Ok(())
    }
}

/// Whether the edge opposite corner `k` of `t` fails the perturbed incircle
/// test against the far apex (coordinates in `t`'s frame, see `quad`).
#[inline]
fn edge_illegal(coords: &[[[f64; 2]; 3]], adjacency: &[[u32; 3]], t: usize, k: usize) -> bool {
    let (t2, k2) = unpack(adjacency[t][k]);
    let [r, p, q, s] = quad_points(coords, t, k, t2 as usize, k2);
    in_circle_perturbed(r, p, q, s)
}

/// The orientation pass of [`PeriodicTriangulation::displace`]: every
/// triangle's corner coordinates at the candidate positions, and whether it
/// is inverted (not strictly counter-clockwise, by the exact [`orient2d`]).
struct OrientPass<'a> {
    triangles: &'a [[u32; 3]],
    offsets: &'a [[[i32; 2]; 3]],
    candidate: &'a [[f64; 2]],
    periodic_box: PeriodicBox,
}

impl OrientPass<'_> {
    /// Triangles `start..start + coords.len()`; whether any is inverted
    /// (its flag 1). With `wide`, four at a time in AVX2 (the same
    /// coordinates to the bit, the same exact answers).
    fn run(
        &self,
        start: usize,
        coords: &mut [[[f64; 2]; 3]],
        flags: &mut [u8],
        wide: bool,
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        if wide {
            // SAFETY: `wide` comes from `wide_lanes`, which checked for AVX2.
            return unsafe { self.triangles_avx2(start, coords, flags) };
        }
        let _ = wide;
        one_by_one(start, coords, flags, |t| self.triangle(t))
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn triangles_avx2(&self, start: usize, coords: &mut [[[f64; 2]; 3]], flags: &mut [u8]) -> bool {
        let four =
            |t, coords: &mut [_], flags: &mut [u8]| wide::orient_four(self, t, coords, flags);
        by_fours(start, coords, flags, four, |t| self.triangle(t))
    }

    /// Triangle `t`'s corners and inverted flag.
    #[inline(always)]
    fn triangle(&self, t: usize) -> ([[f64; 2]; 3], u8) {
        let (v, o, b) = (&self.triangles[t], &self.offsets[t], &self.periodic_box);
        let a = self.candidate[v[0] as usize];
        let p = b.shifted(self.candidate[v[1] as usize], o[1]);
        let q = b.shifted(self.candidate[v[2] as usize], o[2]);
        ([a, p, q], u8::from(orient2d(a, p, q) <= 0.0))
    }
}

/// A per-triangle pass over triangles `start..start + records.len()`, one
/// at a time: `one(t)` gives triangle `t`'s record and flag. Whether any
/// flag is set.
#[inline(always)]
fn one_by_one<R>(
    start: usize,
    records: &mut [R],
    flags: &mut [u8],
    one: impl Fn(usize) -> (R, u8),
) -> bool {
    let mut any = 0;
    for (j, (record, flag)) in records.iter_mut().zip(flags).enumerate() {
        (*record, *flag) = one(start + j);
        any |= *flag;
    }
    any != 0
}

/// [`one_by_one`] with the groups of four triangles through the wide
/// kernel `four(t, records, flags)` (four entries each, returning the union
/// of their flags) and only the remainder one at a time.
#[inline(always)]
fn by_fours<R>(
    start: usize,
    records: &mut [R],
    flags: &mut [u8],
    mut four: impl FnMut(usize, &mut [R], &mut [u8]) -> u8,
    one: impl Fn(usize) -> (R, u8),
) -> bool {
    let mut any = 0;
    let mut record_fours = records.chunks_exact_mut(4);
    let mut flag_fours = flags.chunks_exact_mut(4);
    let mut t = start;
    for (records, flags) in (&mut record_fours).zip(&mut flag_fours) {
        any |= four(t, records, flags);
        t += 4;
    }
    let rest = record_fours.into_remainder();
    one_by_one(t, rest, flag_fours.into_remainder(), one) || any != 0
}

/// The triangles with a corner at one of `cells` into `around` (cleared
/// first), each once, in the order of a counter-clockwise walk around each
/// cell from its `vertex_corner`; with `and_twins`, then also their edge
/// neighbours. A triangle counts as seen when its `triangle_stamp` is
/// `stamp`, which must be a stamp no triangle holds yet.
fn triangles_around(
    cells: &[u32],
    (vertex_corner, adjacency): (&[u32], &[[u32; 3]]),
    (triangle_stamp, stamp): (&mut [u32], u32),
    and_twins: bool,
    around: &mut Vec<u32>,
) {
    around.clear();
    let mut first_time = |t: u32| {
        let seen = triangle_stamp[t as usize] == stamp;
        triangle_stamp[t as usize] = stamp;
        !seen
    };
    for &c in cells {
        let first = vertex_corner[c as usize];
        let mut current = first;
        loop {
            let (t, k) = unpack(current);
            if first_time(t) {
                around.push(t);
            }
            let (t2, k2) = unpack(adjacency[t as usize][next(k)]);
            current = pack(t2, next(k2));
            if current == first {
                break;
            }
        }
    }
    if and_twins {
        for a in 0..around.len() {
            for twin in adjacency[around[a] as usize] {
                let t2 = unpack(twin).0;
                if first_time(t2) {
                    around.push(t2);
                }
            }
        }
    }
}

/// A later round of an update works locally (see `settle`) while fewer
/// than one cell in this many still moves.
const LOCAL_ROUND_FRACTION: usize = 8;

/// Adopt candidate `c` as the cell's position, wrapped into the box;
/// `remaining` becomes what is left of the move `left`. The box lengths the
/// wrap crossed.
#[inline(always)]
fn commit_cell(
    b: &PeriodicBox,
    position: &mut [f64; 2],
    remaining: &mut [f64; 2],
    c: [f64; 2],
    left: [f64; 2],
) -> [i32; 2] {
    *remaining = [
        left[0] - (c[0] - position[0]),
        left[1] - (c[1] - position[1]),
    ];
    let wrap;
    (*position, wrap) = b.wrap_grid_point(c);
    wrap
}

/// Triangles per task of the parallel per-triangle passes of an update
/// (the orientation pass and the Delaunay sweep; a multiple of four).
const TRIANGLE_CHUNK: usize = 1024;

/// The first, read-only sweep of [`PeriodicTriangulation::restore_delaunay`]:
/// per triangle, which of its edges (each tested from its lower
/// `(triangle, corner)` side) are not locally Delaunay, and its circumcentre
/// (which the in-circle filter computes anyway) into its corners' fan slots.
struct SweepPass<'a> {
    coords: &'a [[[f64; 2]; 3]],
    adjacency: &'a [[u32; 3]],
    prefetching: bool,
    /// Where each corner's vertex goes in the fans' per-slot arrays
    /// ([`PeriodicTriangulation::fan_vertices`]). After flips earlier in the same update
    /// this map is stale for the flipped triangles, but still one to one,
    /// and it points into rows of the flips' cells, which
    /// [`PeriodicTriangulation::refresh_fans_after_flips`] refills.
    slot_of_corner: &'a [[u32; 3]],
    vertices: DisjointSlices<'a, [f64; 2]>,
}

impl SweepPass<'_> {
    /// Triangles `start..start + flags.len()`: bit `k` of a flag marks edge
    /// `k` illegal. Whether any is. With `wide`, four triangles at a time in
    /// AVX2 (the same vertices to the bit, the same exact answers).
    fn run(&self, start: usize, flags: &mut [u8], wide: bool) -> bool {
        #[cfg(target_arch = "x86_64")]
        if wide {
            // SAFETY: `wide` comes from `wide_lanes`, which checked for AVX2.
            return unsafe { self.triangles_avx2(start, flags) };
        }
        let _ = wide;
        self.one_by_one(start, flags)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn triangles_avx2(&self, start: usize, flags: &mut [u8]) -> bool {
        let mut any = 0;
        let mut fours = flags.chunks_exact_mut(4);
        let mut t = start;
        for flags in &mut fours {
            for j in 0..4 {
                self.prefetch_ahead(t + j);
            }
            any |= wide::sweep_four(self, t, flags);
            t += 4;
        }
        self.one_by_one(t, fours.into_remainder()) || any != 0
    }

    /// Triangles `start..start + flags.len()` one at a time; whether any
    /// edge is illegal.
    #[inline(always)]
    fn one_by_one(&self, start: usize, flags: &mut [u8]) -> bool {
        let mut any = 0;
        for (j, flag) in flags.iter_mut().enumerate() {
            *flag = self.triangle(start + j);
            any |= *flag;
        }
        any != 0
    }

    /// On large systems, start loading the coordinates of the neighbours that
    /// triangle `t + PREFETCH_TRIANGLES` will read.
    #[inline(always)]
    fn prefetch_ahead(&self, t: usize) {
        if let Some(ahead) = self
            .adjacency
            .get(t + PREFETCH_TRIANGLES)
            .filter(|_| self.prefetching)
        {
            for &twin in ahead {
                // A record is 48 bytes, so about half of them straddle two
                // cache lines, and the corners the in-circle test reads may
                // lie in the second: fetch both (the same line twice for
                // the others). With the first line only, the sweep waited
                // on these loads (docs/benchmarks.md, session 16).
                let record = self.coords.as_ptr().wrapping_add(unpack(twin).0 as usize);
                prefetch(record);
                prefetch(record.cast::<u8>().wrapping_add(RECORD_LAST_BYTE));
            }
            // And the fan slots its vertices will be written to.
            for &slot in &self.slot_of_corner[t + PREFETCH_TRIANGLES] {
                prefetch(self.vertices.address_of(slot as usize));
            }
        }
    }

    /// Triangle `t`'s illegal-edge bits; its vertex into its fan slots.
    #[inline(always)]
    fn triangle(&self, t: usize) -> u8 {
        self.prefetch_ahead(t);
        let (frame, lifted) = CircumcentreFrame::of(&self.coords[t]);
        for (&slot, vertex) in self.slot_of_corner[t].iter().zip(&frame.vertex_from) {
            // SAFETY: `slot_of_corner` is one to one, so each slot is
            // written by one corner only, and its entries are slots
            // (`validate` checks both).
            unsafe { *self.vertices.item_unchecked(slot as usize) = *vertex };
        }
        let mut bits = 0u8;
        for k in 0..3 {
            let twin = self.adjacency[t][k];
            if twin > pack(t as u32, k) {
                let (t2, k2) = unpack(twin);
                if lifted.contains_far_apex(self.coords, t, k, t2 as usize, k2) {
                    bits |= 1 << k;
                }
            }
        }
        bits
    }
}

/// The AVX2 build of [`SweepPass::triangle`], four triangles per register.
#[cfg(target_arch = "x86_64")]
mod wide {
    use std::arch::x86_64::*;

    use super::{
        in_circle_perturbed, next, orient2d, pack, quad_points, unpack, OrientPass, PeriodicBox,
        SweepPass, LIFTED_ERRBOUND, PARALLEL_GRAIN, PREVIOUS_CORNER,
    };
    use crate::lanes::avx2::{
        abs, circumcentres, lanes_of, pair, store_records, transpose, Circumcentres,
    };
    use crate::predicates::CCW_ERRBOUND_A;

    /// [`super::candidates_of`], two points per register: the same
    /// operations as [`crate::PeriodicBox::snap`] on each coordinate (a pair
    /// with a coordinate too large for its fast path goes to `snap` itself),
    /// and the same test of the box (a coordinate is outside if its sign bit
    /// is set or it is not below its side, NaN included: what comparing
    /// bit patterns decides).
    #[target_feature(enable = "avx2")]
    pub(super) fn candidates_of(
        b: &PeriodicBox,
        positions: &[[f64; 2]],
        moves: &[[f64; 2]],
        candidate: &mut [[f64; 2]],
        limit: f64,
        outside: &mut [bool],
    ) -> bool {
        assert!(positions.len() == candidate.len() && moves.len() == candidate.len());
        let (magic, fast_below) = (
            _mm256_set1_pd(PeriodicBox::SNAP_MAGIC),
            _mm256_set1_pd(PeriodicBox::SNAP_FAST_BELOW),
        );
        let (grid, inverse) = (_mm256_set1_pd(b.grid()), _mm256_set1_pd(b.inverse_grid()));
        let sides = _mm256_setr_pd(b.lx(), b.ly(), b.lx(), b.ly());
        let limits = _mm256_set1_pd(limit);
        let mut refused = 0;
        let blocks = candidate
            .chunks_mut(PARALLEL_GRAIN)
            .zip(positions.chunks(PARALLEL_GRAIN))
            .zip(moves.chunks(PARALLEL_GRAIN));
        for (((candidate, positions), moves), outside) in blocks.zip(outside) {
            let mut beyond = 0;
            let mut pairs = candidate.chunks_exact_mut(2);
            let mut at = 0;
            for c in &mut pairs {
                // SAFETY: `positions` and `moves` have two points (four
                // f64) at `at`, as `candidate` has.
                let (p, d) = unsafe {
                    (
                        _mm256_loadu_pd(positions.as_ptr().add(at).cast()),
                        _mm256_loadu_pd(moves.as_ptr().add(at).cast()),
                    )
                };
                at += 2;
                let magnitude = _mm256_andnot_pd(_mm256_set1_pd(-0.0), d);
                // Not below the limit (NaN included): refused.
                refused |= _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLT_UQ>(magnitude, limits));
                let v = _mm256_mul_pd(_mm256_add_pd(p, d), inverse);
                let v_magnitude = _mm256_andnot_pd(_mm256_set1_pd(-0.0), v);
                let fast = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(v_magnitude, fast_below));
                let snapped = if fast == 0b1111 {
                    _mm256_mul_pd(_mm256_sub_pd(_mm256_add_pd(v, magic), magic), grid)
                } else {
                    let (p, d) = (&positions[at - 2..at], &moves[at - 2..at]);
                    _mm256_setr_pd(
                        b.snap(p[0][0] + d[0][0]),
                        b.snap(p[0][1] + d[0][1]),
                        b.snap(p[1][0] + d[1][0]),
                        b.snap(p[1][1] + d[1][1]),
                    )
                };
                // SAFETY: `c` is two points, four f64.
                unsafe { _mm256_storeu_pd(c.as_mut_ptr().cast(), snapped) };
                beyond |= _mm256_movemask_pd(snapped)
                    | _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLT_UQ>(snapped, sides));
            }
            // An odd point at the end of the block, by the portable build.
            let mut odd_outside = [false];
            let odd_fine = super::candidates_one_by_one(
                b,
                &positions[at..],
                &moves[at..],
                pairs.into_remainder(),
                limit,
                &mut odd_outside,
            );
            refused |= i32::from(!odd_fine);
            *outside = beyond != 0 || odd_outside[0];
        }
        refused == 0
    }

    /// Triangles `t..t + 4` (`flags` has four entries): as
    /// [`SweepPass::triangle`] ([`super::CircumcentreFrame::of`] and
    /// [`super::LiftedTriangle::contains_far_apex`]), operation for
    /// operation; the few edges whose filter cannot decide go to the exact
    /// predicate one by one. The circumcentres go to the fans' slots from
    /// the registers. Returns the union of the flags.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) fn sweep_four(pass: &SweepPass<'_>, t: usize, flags: &mut [u8]) -> u8 {
        assert!(flags.len() == 4);
        let coords: &[[[f64; 2]; 3]; 4] = pass.coords[t..t + 4].try_into().unwrap();
        let lanes = circumcentres(coords);
        let Circumcentres {
            corners,
            b: (bx, by),
            e: (ex, ey),
            bb,
            ee,
            half_det,
            numerator: (nx, ny),
            u: (ux, uy),
            ..
        } = lanes;
        let (c0x, c0y) = corners[0];
        let (sub, add, mul) = (_mm256_sub_pd, _mm256_add_pd, _mm256_mul_pd);
        // Per triangle: its vertex relative to corners 0 and 1, then 2.
        let heads = transpose([ux, uy, sub(ux, bx), sub(uy, by)]);
        let (tails_x, tails_y) = (sub(ux, ex), sub(uy, ey));
        let (even, odd) = (
            _mm256_unpacklo_pd(tails_x, tails_y),
            _mm256_unpackhi_pd(tails_x, tails_y),
        );
        let tails = [
            _mm256_castpd256_pd128(even),
            _mm256_castpd256_pd128(odd),
            _mm256_extractf128_pd::<1>(even),
            _mm256_extractf128_pd::<1>(odd),
        ];
        let slots: &[[u32; 3]; 4] = pass.slot_of_corner[t..t + 4].try_into().unwrap();
        for ((head, tail), slots) in heads.into_iter().zip(tails).zip(slots) {
            let vertices = [
                _mm256_castpd256_pd128(head),
                _mm256_extractf128_pd::<1>(head),
                tail,
            ];
            for (&slot, vertex) in slots.iter().zip(vertices) {
                // SAFETY: `slot_of_corner` is one to one, so each slot is
                // written by one corner only, and its entries are slots
                // (`validate` checks both); the slot holds two f64.
                unsafe {
                    _mm_storeu_pd(
                        pass.vertices.item_unchecked(slot as usize).as_mut_ptr(),
                        vertex,
                    )
                };
            }
        }
        let scale_x = add(mul(abs(ey), bb), mul(abs(by), ee));
        let scale_y = add(mul(abs(bx), ee), mul(abs(ex), bb));
        let half_det_scale = add(abs(mul(bx, ey)), abs(mul(by, ex)));
        let errbound = _mm256_set1_pd(LIFTED_ERRBOUND);
        let mut bits = [0u8; 4];
        let adjacency: &[[u32; 3]; 4] = pass.adjacency[t..t + 4].try_into().unwrap();
        for k in 0..3 {
            let mut far = [(0usize, 0usize); 4];
            let mut live = 0;
            for j in 0..4 {
                let twin = adjacency[j][k];
                // Each edge is tested from its lower (triangle, corner) side.
                live |= i32::from(twin > pack((t + j) as u32, k)) << j;
                let (t2, k2) = unpack(twin);
                far[j] = (t2 as usize, k2);
            }
            if live == 0 {
                continue;
            }
            let corner = |j: usize, k2: usize| {
                debug_assert!(far[j].0 < pass.coords.len() && k2 < 3);
                // SAFETY: every adjacency entry names a triangle of the
                // triangulation and one of its three corners, which
                // `PeriodicTriangulation::validate` checks; unchecked, since
                // these indices were a fifth of the sweep's instructions.
                pair(unsafe { pass.coords.get_unchecked(far[j].0).get_unchecked(k2) })
            };
            let apex = |j: usize| corner(j, far[j].1);
            let shared = |j: usize| corner(j, PREVIOUS_CORNER[far[j].1]);
            let (ax, ay) = lanes_of([apex(0), apex(1), apex(2), apex(3)]);
            let (qx, qy) = lanes_of([shared(0), shared(1), shared(2), shared(3)]);
            let (px, py) = corners[next(k)];
            // The far apex in t's frame, relative to corner 0.
            let sx = sub(add(ax, sub(px, qx)), c0x);
            let sy = sub(add(ay, sub(py, qy)), c0y);
            let ss = add(mul(sx, sx), mul(sy, sy));
            let det = sub(mul(ss, half_det), add(mul(sx, nx), mul(sy, ny)));
            let permanent = add(
                add(mul(ss, half_det_scale), mul(abs(sx), scale_x)),
                mul(abs(sy), scale_y),
            );
            let bound = mul(errbound, permanent);
            let outside = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(det, bound));
            let minus_det = _mm256_xor_pd(det, _mm256_set1_pd(-0.0));
            let inside = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(minus_det, bound));
            // Inside for sure, or undecided by the filter.
            let mut open = live & !outside;
            while open != 0 {
                let j = open.trailing_zeros() as usize;
                open &= open - 1;
                let illegal = inside & (1 << j) != 0 || {
                    let [r, p, q, apex] = quad_points(pass.coords, t + j, k, far[j].0, far[j].1);
                    in_circle_perturbed(r, p, q, apex)
                };
                if illegal {
                    bits[j] |= 1 << k;
                }
            }
        }
        flags.copy_from_slice(&bits);
        bits[0] | bits[1] | bits[2] | bits[3]
    }

    /// Triangles `t..t + 4` of the orientation pass (`coords` and `flags`
    /// have four entries), as [`OrientPass::triangle`] with the filter of
    /// [`orient2d`]; the undecided go to it one by one. Whether any is
    /// inverted.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) fn orient_four(
        pass: &OrientPass<'_>,
        t: usize,
        coords: &mut [[[f64; 2]; 3]],
        flags: &mut [u8],
    ) -> u8 {
        assert!(coords.len() == 4 && flags.len() == 4);
        let v: &[[u32; 3]; 4] = pass.triangles[t..t + 4].try_into().unwrap();
        let o: &[[[i32; 2]; 3]; 4] = pass.offsets[t..t + 4].try_into().unwrap();
        let at = |j: usize, k: usize| {
            let cell = v[j][k] as usize;
            debug_assert!(cell < pass.candidate.len());
            // SAFETY: every corner of every triangle is a cell of the
            // triangulation, which `PeriodicTriangulation::validate` checks.
            pair(unsafe { pass.candidate.get_unchecked(cell) })
        };
        let (ax, ay) = lanes_of([at(0, 0), at(1, 0), at(2, 0), at(3, 0)]);
        let (sub, add, mul) = (_mm256_sub_pd, _mm256_add_pd, _mm256_mul_pd);
        let (lx, ly) = (
            _mm256_set1_pd(pass.periodic_box.lx()),
            _mm256_set1_pd(pass.periodic_box.ly()),
        );
        // As `PeriodicBox::shifted`: p + offset * side, the offset exact in f64.
        let shifted = |k: usize| {
            let (x, y) = lanes_of([at(0, k), at(1, k), at(2, k), at(3, k)]);
            let ox = _mm256_cvtepi32_pd(_mm_setr_epi32(
                o[0][k][0], o[1][k][0], o[2][k][0], o[3][k][0],
            ));
            let oy = _mm256_cvtepi32_pd(_mm_setr_epi32(
                o[0][k][1], o[1][k][1], o[2][k][1], o[3][k][1],
            ));
            (add(x, mul(ox, lx)), add(y, mul(oy, ly)))
        };
        let ((px, py), (qx, qy)) = (shifted(1), shifted(2));
        store_records(coords, [ax, ay, px, py, qx, qy]);
        // `orient2d`'s filter: (a - q) x (p - q) against its error bound.
        let det_left = mul(sub(ax, qx), sub(py, qy));
        let det_right = mul(sub(ay, qy), sub(px, qx));
        let det = sub(det_left, det_right);
        let bound = mul(
            _mm256_set1_pd(CCW_ERRBOUND_A),
            add(abs(det_left), abs(det_right)),
        );
        let positive = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(det, bound));
        let minus_det = _mm256_xor_pd(det, _mm256_set1_pd(-0.0));
        let negative = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(minus_det, bound));
        let mut any = 0;
        for (j, flag) in flags.iter_mut().enumerate() {
            let inverted = if positive & (1 << j) != 0 {
                false
            } else if negative & (1 << j) != 0 {
                true
            } else {
                let [a, p, q] = coords[j];
                orient2d(a, p, q) <= 0.0
            };
            *flag = u8::from(inverted);
            any |= *flag;
        }
        any
    }
}

/// The Voronoi vertex of one triangle (its circumcentre `u`) relative to
/// each corner: `vertex_from[k] = u - (corner k - corner 0)`, so entry 0 is
/// `u` itself. Four entries, so that a corner index (two bits) needs no
/// bounds check; the fourth holds `(1/D, 0)`, see
/// [`Self::inverse_denominator`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CircumcentreFrame {
    /// The circumcentre relative to corners 0, 1, 2, then `(1/D, 0)`.
    pub vertex_from: [[f64; 2]; 4],
}

impl CircumcentreFrame {
    /// The frame of the triangle with corner coordinates `corners` (in one
    /// periodic frame, as [`PeriodicTriangulation::triangle_coordinates`]
    /// holds them): the same operations as the update's sweep, so the same
    /// bits as the fans' vertices.
    #[inline]
    pub fn from_corners(corners: &[[f64; 2]; 3]) -> Self {
        Self::of(corners).0
    }

    /// `1/D` for the circumcentre `u = N / D` of corners `(0, b, c)`,
    /// `D = 2 (b_x c_y - b_y c_x)`: computed once per triangle by the sweep,
    /// it spares the force Jacobians (physics.md sec. 2) a division.
    #[inline]
    pub fn inverse_denominator(&self) -> f64 {
        self.vertex_from[3][0]
    }
}

/// What the in-circle filter needs of a triangle with corner 0 at the
/// origin and corners `b`, `c`: the circumcentre's numerator
/// `N = (c_y |b|^2 - b_y |c|^2, b_x |c|^2 - c_x |b|^2)`, the half
/// determinant `Dh = b_x c_y - b_y c_x` (`u = N / (2 Dh)`), and the
/// magnitudes that bound their rounding errors.
#[derive(Clone, Copy)]
struct LiftedTriangle {
    corner0: [f64; 2],
    numerator: [f64; 2],
    half_det: f64,
    numerator_scale: [f64; 2],
    half_det_scale: f64,
}

/// Rounding-error bound of [`LiftedTriangle::contains_far_apex`]'s
/// determinant, relative to its permanent: the first-order bound is
/// `7 eps P` (see there); the margin covers the rounding of `P` itself.
const LIFTED_ERRBOUND: f64 = (12.0 + 128.0 * UNIT_ROUNDOFF) * UNIT_ROUNDOFF;

/// `eps = 2^-53`, the relative rounding error of one operation.
const UNIT_ROUNDOFF: f64 = f64::EPSILON * 0.5;

impl CircumcentreFrame {
    /// The frame of a triangle with corner coordinates `c`, with the
    /// products it shares with the in-circle filter. The arithmetic is that
    /// of [`crate::circumcentre_from_origin`], operation for operation.
    #[inline]
    fn of(c: &[[f64; 2]; 3]) -> (Self, LiftedTriangle) {
        let b = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
        let e = [c[2][0] - c[0][0], c[2][1] - c[0][1]];
        let bb = b[0] * b[0] + b[1] * b[1];
        let ee = e[0] * e[0] + e[1] * e[1];
        let half_det = b[0] * e[1] - b[1] * e[0];
        let inv_d = 0.5 / half_det;
        let numerator = [e[1] * bb - b[1] * ee, b[0] * ee - e[0] * bb];
        let u = [numerator[0] * inv_d, numerator[1] * inv_d];
        let frame = Self {
            vertex_from: [
                u,
                [u[0] - b[0], u[1] - b[1]],
                [u[0] - e[0], u[1] - e[1]],
                [inv_d, 0.0],
            ],
        };
        let lifted = LiftedTriangle {
            corner0: c[0],
            numerator,
            half_det,
            numerator_scale: [
                e[1].abs() * bb + b[1].abs() * ee,
                b[0].abs() * ee + e[0].abs() * bb,
            ],
            half_det_scale: (b[0] * e[1]).abs() + (b[1] * e[0]).abs(),
        };
        (frame, lifted)
    }
}

impl LiftedTriangle {
    /// Whether the far apex across edge `k` of `t` (corner `k2` of `t2`)
    /// lies inside `t`'s circumcircle: the exact perturbed in-circle test,
    /// with a cheaper filter in front of it.
    ///
    /// With corner 0 at the origin and `s` the apex, the in-circle
    /// determinant is `det = |s|^2 Dh - s . N` (negative inside, since
    /// `u = N / (2 Dh)` and `|s - u|^2 < |u|^2`). All inputs are exact grid
    /// differences; to first order in `eps` its computed value is within
    /// `7 eps (|s|^2 |Dh|~ + |s_x| |N_x|~ + |s_y| |N_y|~)`, the `~` being
    /// the sums of absolute values of the products. A certified sign is the
    /// exact sign, so the answer equals [`in_circle_perturbed`]'s, which
    /// decides the rest.
    #[inline(always)]
    fn contains_far_apex(
        &self,
        coords: &[[[f64; 2]; 3]],
        t: usize,
        k: usize,
        t2: usize,
        k2: usize,
    ) -> bool {
        let quad = quad_points(coords, t, k, t2, k2);
        let s = [quad[3][0] - self.corner0[0], quad[3][1] - self.corner0[1]];
        let ss = s[0] * s[0] + s[1] * s[1];
        let det = ss * self.half_det - (s[0] * self.numerator[0] + s[1] * self.numerator[1]);
        let permanent = ss * self.half_det_scale
            + s[0].abs() * self.numerator_scale[0]
            + s[1].abs() * self.numerator_scale[1];
        let bound = LIFTED_ERRBOUND * permanent;
        if det > bound {
            false
        } else if -det > bound {
            true
        } else {
            let [r, p, q, apex] = quad;
            in_circle_perturbed(r, p, q, apex)
        }
    }
}

/// The corner opposite edge `k` of `t`, the edge itself, and the far apex
/// (corner `k2` of `t2`) across it, all in `t`'s coordinate frame:
/// `(r, p, q, s)`. Frames differ by an exact lattice vector, read off `p`.
#[inline]
fn quad_points(
    coords: &[[[f64; 2]; 3]],
    t: usize,
    k: usize,
    t2: usize,
    k2: usize,
) -> [[f64; 2]; 4] {
    let (c, c2) = (&coords[t], &coords[t2]);
    let (r, p, q) = (c[k], c[next(k)], c[prev(k)]);
    let p2 = c2[prev(k2)];
    let s = [c2[k2][0] + (p[0] - p2[0]), c2[k2][1] + (p[1] - p2[1])];
    [r, p, q, s]
}

fn spacing_of(b: &PeriodicBox, n: usize) -> f64 {
    (b.area() / n as f64).sqrt()
}

/// Circumcentre and circumradius of a triangle (plain f64; only used to
/// certify the image band, with a safety margin).
pub(crate) fn circumcircle(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> ([f64; 2], f64) {
    let (bx, by) = (b[0] - a[0], b[1] - a[1]);
    let (cx, cy) = (c[0] - a[0], c[1] - a[1]);
    let d = 2.0 * (bx * cy - by * cx);
    let (bb, cc) = (bx * bx + by * by, cx * cx + cy * cy);
    let ux = (cy * bb - by * cc) / d;
    let uy = (bx * cc - cx * bb) / d;
    ([a[0] + ux, a[1] + uy], (ux * ux + uy * uy).sqrt())
}

/// Triangles (with their offsets and known adjacency) renumbered in order
/// of their highest cell along the Hilbert curve of [`hilbert_order`]
/// through `positions`, ties in their old order. Cells numbered along the
/// curve, as `Simulation` keeps them, then have their triangles numbered in
/// step with them (about two per cell), and passes that go through both in
/// index order read nearby memory in both: update + forces at N = 65536
/// and 262144 took 0.85-0.90x the time (docs/benchmarks.md, session 9).
/// Cells in any other order still get triangles numbered along the curve,
/// local in space. A counting sort, linear in the triangles, so a build
/// costs little more. Also returns the cells in the curve's order.
fn by_highest_cell(
    (triangles, offsets, known): BuiltTriangles,
    positions: &[[f64; 2]],
) -> (BuiltTriangles, Vec<u32>) {
    let ranks = positions.len();
    let mut rank = vec![0u32; ranks];
    let curve = hilbert_order(positions);
    for (r, &i) in curve.iter().enumerate() {
        rank[i as usize] = r as u32;
    }
    let highest = |v: &[u32; 3]| v.iter().map(|&c| rank[c as usize]).max().unwrap_or(0);
    let mut start = vec![0u32; ranks + 1];
    for v in &triangles {
        start[highest(v) as usize + 1] += 1;
    }
    for r in 0..ranks {
        start[r + 1] += start[r];
    }
    let mut renumbered = vec![0u32; triangles.len()];
    let mut order = vec![0u32; triangles.len()];
    for (t, v) in triangles.iter().enumerate() {
        let slot = &mut start[highest(v) as usize];
        renumbered[t] = *slot;
        order[*slot as usize] = t as u32;
        *slot += 1;
    }
    let relink = |twins: [u32; 3]| {
        twins.map(|packed| {
            if packed == NONE {
                NONE
            } else {
                let (t, k) = unpack(packed);
                pack(renumbered[t as usize], k)
            }
        })
    };
    (
        (
            order.iter().map(|&t| triangles[t as usize]).collect(),
            order.iter().map(|&t| offsets[t as usize]).collect(),
            order.iter().map(|&t| relink(known[t as usize])).collect(),
        ),
        curve,
    )
}

/// Walk the corners around one cell counter-clockwise from `first` into
/// `row`; the number of corners, or `None` if the fan does not close within
/// the row.
fn walk_fan(first: u32, adjacency: &[[u32; 3]], row: &mut [u32]) -> Option<usize> {
    let mut current = first;
    let mut count = 0;
    loop {
        if count == row.len() {
            return None;
        }
        row[count] = current;
        count += 1;
        let (t, k) = unpack(current);
        let (t2, k2) = unpack(adjacency[t as usize][next(k)]);
        current = pack(t2, next(k2));
        if current == first {
            return Some(count);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_wrapping_stamp_counter_leaves_no_stale_marks() {
        // Updates with cut moves (repair loops, local rounds, fan refreshes)
        // across the wrap of the stamp counter, every old mark set to the
        // first stamp after the wrap: the results must be those of a copy
        // far from the wrap.
        let n = 400;
        let b = PeriodicBox::square(20.0).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(61);
        let p: Vec<[f64; 2]> = (0..n)
            .map(|_| [20.0 * rng.random::<f64>(), 20.0 * rng.random::<f64>()])
            .collect();
        let mut plain = PeriodicTriangulation::new(&p, b).unwrap();
        plain.displace(&vec![[0.0; 2]; n], None).unwrap();
        let mut wrapping = plain.clone();
        wrapping.stamp = u32::MAX;
        wrapping.cell_stamp.fill(1);
        wrapping.triangle_stamp.fill(1);
        let mut cut = 0;
        for _ in 0..12 {
            let d: Vec<[f64; 2]> = (0..n)
                .map(|_| {
                    [
                        0.3 * (rng.random::<f64>() - 0.5),
                        0.3 * (rng.random::<f64>() - 0.5),
                    ]
                })
                .collect();
            let a = plain.displace(&d, None).unwrap();
            let w = wrapping.displace(&d, None).unwrap();
            assert_eq!((a.flips, a.substeps), (w.flips, w.substeps));
            assert_eq!(plain.to_parts(), wrapping.to_parts());
            wrapping.validate().unwrap();
            cut += a.substeps;
        }
        assert!(cut > 0, "no move was cut short");
        assert!(wrapping.stamp < 1000, "the counter did not wrap");
    }

    #[test]
    fn commits_by_exchange_are_the_full_commits() {
        // Systems of 1 to 12 cells, whose uncut moves can need a rebuild (so
        // that `remaining` is formed from the exchanged arrays), and one of
        // 3000 whose moves wrap cells across the box and invert triangles.
        let mut rng = rand::rngs::StdRng::seed_from_u64(62);
        let (mut rebuilt_after_exchange, mut wraps, mut cut) = (0, 0, 0);
        for n in (1..=12).chain([3000]) {
            let side = (n as f64).sqrt();
            let b = PeriodicBox::new(side, 1.3 * side).unwrap();
            let p: Vec<[f64; 2]> = (0..n)
                .map(|_| [side * rng.random::<f64>(), 1.3 * side * rng.random::<f64>()])
                .collect();
            let mut exchanging = PeriodicTriangulation::new(&p, b).unwrap();
            let mut full = exchanging.clone();
            full.exchange_commits = false;
            let (mut images, mut full_images) = (vec![[0; 2]; n], vec![[0; 2]; n]);
            for step in 0..300 {
                let scale = if step % 3 == 0 { 0.4 } else { 0.05 };
                let d: Vec<[f64; 2]> = (0..n)
                    .map(|_| {
                        let r = [rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5];
                        [scale * r[0], scale * r[1]]
                    })
                    .collect();
                let before = images.clone();
                let a = exchanging.displace(&d, Some(&mut images)).unwrap();
                let f = full.displace(&d, Some(&mut full_images)).unwrap();
                assert_eq!(a, f, "n {n}, step {step}");
                assert_eq!(images, full_images);
                let bits = |t: &PeriodicTriangulation| {
                    let p = t.positions.iter();
                    p.map(|p| p.map(f64::to_bits)).collect::<Vec<_>>()
                };
                assert_eq!(bits(&exchanging), bits(&full), "n {n}, step {step}");
                assert_eq!(exchanging.to_parts(), full.to_parts());
                assert_eq!(exchanging.last_flips(), full.last_flips());
                rebuilt_after_exchange += usize::from(a.rebuilt && a.substeps == 0);
                wraps += images.iter().zip(&before).filter(|(a, b)| a != b).count();
                cut += a.substeps;
            }
            exchanging.validate().unwrap();
        }
        eprintln!("rebuilt after an exchange {rebuilt_after_exchange}, wraps {wraps}, cut {cut}");
        assert!(rebuilt_after_exchange > 10 && wraps > 1000 && cut > 100);
    }

    /// Triangle 0 = `c`, triangle 1 across its edge 0 with the far apex
    /// `apex`, stored in a frame shifted by `shift` (as periodic frames are).
    fn quad_of(c: [[f64; 2]; 3], apex: [f64; 2], shift: [f64; 2]) -> Vec<[[f64; 2]; 3]> {
        let moved = |p: [f64; 2]| [p[0] + shift[0], p[1] + shift[1]];
        vec![c, [moved(apex), moved(c[2]), moved(c[1])]]
    }

    fn agrees(coords: &[[[f64; 2]; 3]]) -> bool {
        let (_, lifted) = CircumcentreFrame::of(&coords[0]);
        let filtered = lifted.contains_far_apex(coords, 0, 0, 1, 0);
        let [r, p, q, s] = quad_points(coords, 0, 0, 1, 0);
        filtered == in_circle_perturbed(r, p, q, s)
    }

    #[test]
    fn a_moved_fan_row_gets_its_headroom_whatever_the_walk_scratch() {
        // Rows of every length move, including those whose new row is longer
        // than the scratch the walk used (7 corners: 9 slots, scratch 8).
        let b = PeriodicBox::new(20.0, 15.0).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let pts: Vec<[f64; 2]> = (0..300)
            .map(|_| [rng.random::<f64>() * 20.0, rng.random::<f64>() * 15.0])
            .collect();
        let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
        let lengths: std::collections::BTreeSet<u32> = tri.fans.len.iter().copied().collect();
        assert!(lengths.contains(&7), "no cell of 7 neighbours: {lengths:?}");
        for i in 0..pts.len() {
            // As if the row had been laid out for a single corner.
            tri.fans.capacity[i] = 1;
            tri.move_fan_row(i).unwrap();
            let capacity = tri.fans.capacity[i];
            let len = tri.fans.len[i];
            assert_eq!(
                capacity,
                (len + FAN_HEADROOM).max(CellFans::MIN_CAPACITY),
                "cell {i}"
            );
        }
        tri.validate().unwrap();
        let fresh = PeriodicTriangulation::from_parts(b, tri.to_parts()).unwrap();
        for i in 0..pts.len() {
            let (kept, built) = (&tri.fans, &fresh.fans);
            assert_eq!(kept.corners[kept.row(i)], built.corners[built.row(i)]);
        }
    }

    #[test]
    fn lifted_filter_agrees_with_the_exact_predicate() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        // Grid coordinates, as the triangulation stores them.
        let grid = |x: f64| (x * 2f64.powi(40)).round() / 2f64.powi(40);
        let mut near = 0;
        for trial in 0..200_000 {
            let mut corner = || {
                [
                    grid(rng.random::<f64>() * 3.0),
                    grid(rng.random::<f64>() * 3.0),
                ]
            };
            let mut c = [corner(), corner(), corner()];
            if orient2d(c[0], c[1], c[2]) <= 0.0 {
                c.swap(1, 2);
            }
            if orient2d(c[0], c[1], c[2]) <= 0.0 {
                continue;
            }
            let (centre, radius) = circumcircle(c[0], c[1], c[2]);
            // Half the apexes within a few grid steps of the circle, where
            // the filter must hand over to the exact test.
            let angle = rng.random::<f64>() * std::f64::consts::TAU;
            let offset = if trial % 2 == 0 {
                near += 1;
                (rng.random::<f64>() - 0.5) * 1e-11
            } else {
                (rng.random::<f64>() - 0.5) * radius
            };
            let r = radius + offset;
            let apex = [
                grid(centre[0] + r * angle.cos()),
                grid(centre[1] + r * angle.sin()),
            ];
            let shift = [8.0 * f64::from(trial % 3), -4.0 * f64::from(trial % 2)];
            assert!(
                agrees(&quad_of(c, apex, shift)),
                "trial {trial}: {c:?} {apex:?}"
            );
        }
        assert!(near > 50_000);
    }

    #[test]
    fn lifted_filter_on_cocircular_lattices() {
        // Unit square and regular-hexagon neighbours: the exact determinant is
        // zero and the perturbation decides, through any periodic frame.
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]];
        let h = 3f64.sqrt() / 2.0;
        let grid = |x: f64| (x * 2f64.powi(46)).round() / 2f64.powi(46);
        let hexagon = [[0.0, 0.0], [1.0, 0.0], [0.5, grid(h)]];
        for shift in [[0.0, 0.0], [16.0, 0.0], [-8.0, 32.0]] {
            assert!(agrees(&quad_of(square, [0.0, 1.0], shift)));
            assert!(agrees(&quad_of(hexagon, [1.5, grid(h)], shift)));
            assert!(agrees(&quad_of(hexagon, [0.5, -grid(h)], shift)));
        }
    }

    #[test]
    fn avx2_sweep_matches_the_portable_one() {
        if !wide_lanes() {
            eprintln!("AVX2 build not in use on this CPU: nothing to compare");
            return;
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let b = PeriodicBox::new(16.0, 16.0).unwrap();
        let square: Vec<[f64; 2]> = (0..256)
            .map(|k| [f64::from(k % 16) + 0.5, f64::from(k / 16) + 0.5])
            .collect();
        let random: Vec<[f64; 2]> = (0..1001)
            .map(|_| [16.0 * rng.random::<f64>(), 16.0 * rng.random::<f64>()])
            .collect();
        let mut illegal = [0; 5];
        // The lattice's edges are all cocircular ties, which the filter
        // leaves to the exact predicate; turned by a quarter, its diagonals
        // are the ones the tie-break rejects. Moved points leave many edges
        // illegal.
        let cases = [
            (&square, 0.0, false),
            (&square, 0.0, true),
            (&square, 1e-9, false),
        ];
        let cases = cases
            .into_iter()
            .chain([(&random, 0.0, false), (&random, 0.2, false)]);
        for (case, (points, step, turn)) in cases.enumerate() {
            let mut tri = PeriodicTriangulation::new(points, b).unwrap();
            for p in &mut tri.positions {
                if turn {
                    *p = [p[1], 16.0 - p[0]];
                }
                *p = [
                    b.snap(p[0] + step * (rng.random::<f64>() - 0.5)),
                    b.snap(p[1] + step * (rng.random::<f64>() - 0.5)),
                ];
            }
            tri.refresh_coordinates();
            let nt = tri.coords.len();
            let slots = tri.fans.corners.len();
            let run = |wide: bool| {
                let mut flags = vec![0u8; nt];
                let mut vertices = vec![[f64::NAN; 2]; slots];
                let pass = SweepPass {
                    coords: &tri.coords,
                    adjacency: &tri.adjacency,
                    prefetching: true,
                    slot_of_corner: &tri.fans.slot_of_corner,
                    vertices: DisjointSlices::new(&mut vertices),
                };
                // Chunks of 12, then a remainder of 2 or 1 (nt is 512 or 2002).
                for (c, f) in flags.chunks_mut(12).enumerate() {
                    pass.run(12 * c, f, wide);
                }
                (flags, vertices)
            };
            let (flags, vertices) = run(false);
            let (wide_flags, wide_vertices) = run(true);
            assert_eq!(flags, wide_flags);
            for t in 0..nt {
                let frame = tri.circumcentre_frame(t);
                // Both builds put every corner's vertex into its fan slot.
                for (k, &slot) in tri.fans.slot_of_corner[t].iter().enumerate() {
                    let slot = slot as usize;
                    let vertex = frame.vertex_from[k].map(f64::to_bits);
                    assert_eq!(vertices[slot].map(f64::to_bits), vertex, "{t} {k}");
                    let wide = wide_vertices[slot].map(f64::to_bits);
                    assert_eq!(wide, vertex, "triangle {t} corner {k}");
                }
            }
            illegal[case] = flags.iter().filter(|&&f| f != 0).count();
        }
        eprintln!("triangles with illegal edges: {illegal:?}");
        assert!(illegal[1] > 100 && illegal[4] > 100, "{illegal:?}");
    }

    #[test]
    fn avx2_candidates_match_the_portable_ones() {
        if !wide_lanes() {
            eprintln!("AVX2 build not in use on this CPU: nothing to compare");
            return;
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let b = PeriodicBox::new(12.0, 7.5).unwrap();
        let (lx, ly) = (b.lx(), b.ly());
        let limit = 3.0;
        // Blocks of PARALLEL_GRAIN and an odd point at the end; moves that
        // stay inside, leave by each side, land on 0 and on the side
        // exactly, are at or beyond the limit, NaN or infinite, and
        // positions far outside (the snap's slow path).
        for n in [
            1,
            2,
            7,
            PARALLEL_GRAIN,
            PARALLEL_GRAIN + 3,
            3 * PARALLEL_GRAIN + 1,
        ] {
            for case in 0..8 {
                let positions: Vec<[f64; 2]> = (0..n)
                    .map(|_| {
                        [
                            b.snap(rng.random_range(0.0..lx)),
                            b.snap(rng.random_range(0.0..ly)),
                        ]
                    })
                    .collect();
                let mut moves: Vec<[f64; 2]> = (0..n)
                    .map(|_| [rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01)])
                    .collect();
                let mut positions = positions;
                let i = rng.random_range(0..n);
                match case {
                    0 => {}
                    1 => moves[i] = [-positions[i][0], lx - positions[i][1]],
                    2 => moves[i] = [lx - positions[i][0], -positions[i][1] - 1e-3],
                    3 => moves[i][1] = limit,
                    4 => moves[i][0] = f64::NAN,
                    5 => moves[i][1] = -f64::INFINITY,
                    6 => positions[i] = [1e300, -1e300],
                    _ => moves[i] = [-limit * 0.999, ly],
                }
                let blocks = n.div_ceil(PARALLEL_GRAIN);
                let run = |wide: bool| {
                    let mut candidate = vec![[0.0; 2]; n];
                    let mut outside = vec![false; blocks];
                    let fine = if wide {
                        // SAFETY: `wide_lanes` checked for AVX2.
                        unsafe {
                            super::wide::candidates_of(
                                &b,
                                &positions,
                                &moves,
                                &mut candidate,
                                limit,
                                &mut outside,
                            )
                        }
                    } else {
                        candidates_one_by_one(
                            &b,
                            &positions,
                            &moves,
                            &mut candidate,
                            limit,
                            &mut outside,
                        )
                    };
                    let bits: Vec<[u64; 2]> =
                        candidate.iter().map(|c| c.map(f64::to_bits)).collect();
                    (fine, outside, bits)
                };
                let (portable, wide) = (run(false), run(true));
                assert_eq!(portable, wide, "n = {n}, case {case}");
                let within = moves
                    .iter()
                    .all(|d| d[0].abs() < limit && d[1].abs() < limit);
                assert_eq!(portable.0, within, "n = {n}, case {case}");
                if matches!(case, 1 | 2 | 6) {
                    assert!(portable.1[i / PARALLEL_GRAIN], "n = {n}, case {case}");
                }
            }
        }
    }

    #[test]
    fn avx2_orientation_matches_the_portable_one() {
        if !wide_lanes() {
            eprintln!("AVX2 build not in use on this CPU: nothing to compare");
            return;
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(6);
        let b = PeriodicBox::new(16.0, 16.0).unwrap();
        let square: Vec<[f64; 2]> = (0..256)
            .map(|k| [f64::from(k % 16) + 0.5, f64::from(k / 16) + 0.5])
            .collect();
        let random: Vec<[f64; 2]> = (0..1001)
            .map(|_| [16.0 * rng.random::<f64>(), 16.0 * rng.random::<f64>()])
            .collect();
        let mut inverted = [0; 2];
        for (case, points) in [&square, &random].into_iter().enumerate() {
            let tri = PeriodicTriangulation::new(points, b).unwrap();
            let mut candidate: Vec<[f64; 2]> = tri
                .positions
                .iter()
                .map(|p| {
                    let step = if case == 0 { 0.0 } else { 0.6 };
                    [
                        b.snap(p[0] + step * (rng.random::<f64>() - 0.5)),
                        b.snap(p[1] + step * (rng.random::<f64>() - 0.5)),
                    ]
                })
                .collect();
            // On the lattice, every fifth cell moved onto its right-hand
            // neighbour: degenerate triangles, which the filter leaves to
            // the exact predicate.
            if case == 0 {
                for k in (0..256).step_by(5).filter(|k| k % 16 != 15) {
                    candidate[k] = candidate[k + 1];
                }
            }
            let pass = OrientPass {
                triangles: &tri.triangles,
                offsets: &tri.offsets,
                candidate: &candidate,
                periodic_box: b,
            };
            let nt = tri.triangles.len();
            let run = |wide: bool| {
                let mut coords = vec![[[0.0; 2]; 3]; nt];
                let mut flags = vec![0u8; nt];
                let chunks = coords.chunks_mut(12).zip(flags.chunks_mut(12)).enumerate();
                for (c, (co, f)) in chunks {
                    pass.run(12 * c, co, f, wide);
                }
                (coords, flags)
            };
            let (coords, flags) = run(false);
            let (wide_coords, wide_flags) = run(true);
            assert_eq!(flags, wide_flags);
            let bits = |c: &[[f64; 2]; 3]| c.map(|v| v.map(f64::to_bits));
            for (t, (a, b)) in coords.iter().zip(&wide_coords).enumerate() {
                assert_eq!(bits(a), bits(b), "triangle {t}");
            }
            inverted[case] = flags.iter().filter(|&&f| f != 0).count();
        }
        eprintln!("inverted triangles: {inverted:?}");
        assert!(inverted[0] > 10 && inverted[1] > 10, "{inverted:?}");
    }
}
