//! Voronoi-model mechanics: energy, analytic forces, and the overdamped
//! integrators that move cells (thermal, active, FIRE minimisation).
//!
//! Second stage of vmsoft's pipeline: a [`vmsoft_geometry::PeriodicTriangulation`]
//! goes in, the energy `E = sum_i [kA/2 (A_i - A0_i)^2 + kP/2 (P_i - P0_i)^2]` and
//! the forces `F_i = -dE/dr_i` come out ([`VoronoiModel::compute`]).

mod model;
pub mod rng;
mod simulation;

pub use model::{circumcentre_pullback, force_on, ForceWorkspace, VoronoiModel};
pub use simulation::{
    Dynamics, Fire, Integrator, MinimizeReport, Motion, Relaxation, Simulation, SimulationState,
    T1Event, RANDOM_START_RELAX_BUDGET,
};

use thiserror::Error;
use vmsoft_geometry::GeometryError;

/// Errors of the dynamics crate.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DynamicsError {
    /// A model or integrator parameter is out of range.
    #[error("invalid parameter: {0}")]
    Parameter(String),
    /// The run diverged (non-finite forces, a step longer than a cell).
    #[error("the run blew up: {0}")]
    BlowUp(String),
    /// The geometry could not be built or updated.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}

/// Hexagon shape index `sqrt(8 sqrt 3) = 3.7224...`: a regular hexagon of
/// unit area has perimeter `HEXAGON_SHAPE_INDEX`.
pub const HEXAGON_SHAPE_INDEX: f64 = 3.722_419_436_408_398;
