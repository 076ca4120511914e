//! vmsoft: a fast, exact, reproducible simulator of the 2D Voronoi model of
//! dense tissue, with the softness analysis of T1 rearrangements.
//!
//! This facade re-exports two library crates, the simulation core, in the
//! order data flows:
//!
//! 1. [`geometry`]: points on a torus -> exact periodic Delaunay triangulation
//!    -> Voronoi cells;
//! 2. [`dynamics`]: cells -> Voronoi-model energy and forces -> motion.
//!
//! The rest of the pipeline is not re-exported; use its crates directly:
//! `vmsoft-io` (HDF5 trajectories and checkpoints), `vmsoft-run` (scenes and
//! the run loop), `vmsoft-analysis` (the softness analysis on arrays) and
//! `vmsoft-study` (`train`, `isoconf` and `analyze` from files). The root
//! package also holds the cross-crate tests (`tests/`) and the benches
//! (`benches/`).
//!
//! ```
//! use vmsoft::geometry::{PeriodicBox, PeriodicTriangulation};
//! use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
//! let b = PeriodicBox::square(3.0).unwrap();
//! let pts: Vec<[f64; 2]> = (0..9).map(|k| [(k / 3) as f64 + 0.5, (k % 3) as f64 + 0.5]).collect();
//! let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
//! let model = VoronoiModel::monodisperse(9, 3.8, 1.0, 1.0, 1.0).unwrap();
//! let mut forces = vec![[0.0; 2]; 9];
//! let e = model.compute(&mut tri, &mut ForceWorkspace::default(), &mut forces).unwrap();
//! assert!((e - 9.0 * 0.5 * 0.2f64.powi(2)).abs() < 1e-12);
//! ```

pub use vmsoft_dynamics as dynamics;
pub use vmsoft_geometry as geometry;
