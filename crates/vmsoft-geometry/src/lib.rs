//! Exact periodic Delaunay triangulation and Voronoi tessellation in 2D.
//!
//! The first stage of vmsoft's pipeline: points on a rectangular torus ->
//! periodic Delaunay triangulation -> Voronoi cells (areas, perimeters,
//! edges, neighbours). Everything downstream (forces, dynamics, T1 events,
//! structure features) reads these structures.
//!
//! * [`PeriodicBox`]: the torus and its exact coordinate grid.
//! * [`PeriodicTriangulation`]: built once from any point set (degenerate
//!   lattices included), then kept Delaunay by exact edge flips as points
//!   move ([`PeriodicTriangulation::displace`]); every flip is a T1 event.
//! * [`VoronoiGeometry`] and [`Tessellation`]: the dual cells.
//!
//! Predicates are exact (Shewchuk's, behind a floating-point filter) and
//! cocircular ties are broken by a symbolic perturbation that every periodic
//! image agrees on, so the result is a valid torus triangulation on every
//! input, with no random jitter.
//!
//! ```
//! use vmsoft_geometry::{PeriodicBox, Tessellation};
//! let b = PeriodicBox::square(2.0).unwrap();
//! // A square lattice: every vertex is 4-fold degenerate.
//! let pts = [[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5]];
//! let t = Tessellation::new(&pts, b).unwrap();
//! assert!(t.areas().iter().all(|&a| (a - 1.0).abs() < 1e-12));
//! assert_eq!(t.triangles().len(), 8);
//! ```

mod error;
pub mod lanes;
mod periodic_box;
mod planar;
pub use planar::hilbert_order;
pub mod predicates;
mod triangulation;
mod voronoi;

pub use error::GeometryError;
pub use lanes::{avx512_lanes, wide_lanes, KernelBuild};
pub use periodic_box::{PeriodicBox, GRID_BITS};
pub use triangulation::{
    CellFans, CircumcentreFrame, EdgeFlip, FanSlots, FanSlotsMut, PeriodicTriangulation,
    TopologyCounters, TriangulationParts, UpdateReport, NO_CELL,
};
pub use voronoi::{circumcentre_from_origin, Tessellation, VoronoiGeometry};

/// The thread and memory helpers of the geometry's per-cell and
/// per-triangle passes, for the force passes of `vmsoft-dynamics` that run
/// over the same arrays: one chunking ([`kernel::PARALLEL_GRAIN`], so
/// results do not depend on the thread count), disjoint writes from
/// parallel chunks, and software prefetch on large systems.
pub mod kernel {
    pub use crate::voronoi::{
        on_pool_worker, parallel, prefetch, prefetch_pays, DisjointSlices, PARALLEL_GRAIN,
    };
}
