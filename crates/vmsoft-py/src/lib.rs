//! Python bindings of vmsoft: the extension module `vmsoft._vmsoft`.
//!
//! Classes wrap the Rust pipeline, freud-style:
//!
//! * `Box` ([`periodic_box`]): the rectangular torus and its exact coordinate grid;
//! * `Tessellation` ([`tessellation`]): the exact periodic Voronoi tessellation of a
//!   point set, with its cell areas, perimeters, neighbours and polygons;
//! * `VoronoiModel` ([`model`]): the energy
//!   `E = sum_i [kA/2 (A_i - A0_i)^2 + kP/2 (P_i - P0_i)^2]` and forces `F_i = -dE/dr_i`;
//! * `Simulation` ([`simulation`]): thermal or active overdamped dynamics and
//!   FIRE minimisation of a system, stepped in place;
//! * `Trajectory` ([`trajectory`]): reader of the HDF5 trajectory of a run.
//!
//! and functions run whole scenes like `vmsoft simulate` ([`run`]):
//! `simulate`, `resolve_scene`, `example_scene` (returning a `RunSummary`).
//!
//! Every computation runs with the GIL released. Errors of the Rust crates
//! become Python exceptions carrying the Rust message: geometry errors raise
//! `vmsoft.GeometryError` (a `ValueError`), parameter and scene errors raise
//! `ValueError` (naming the key), an existing run output `FileExistsError`,
//! unreadable files `OSError`, blown-up runs `RuntimeError` ([`convert`]).

use pyo3::prelude::*;

mod analysis;
mod convert;
mod features;
mod model;
mod periodic_box;
mod run;
mod simulation;
mod svm;
mod tessellation;
mod trajectory;

/// Large buffers backed by huge pages (see vmsoft-alloc).
#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

/// Python exception types defined by the module.
pub mod errors {
    pyo3::create_exception!(
        vmsoft,
        GeometryError,
        pyo3::exceptions::PyValueError,
        "The periodic tessellation could not be built: bad box, non-finite or \
         coinciding points, no points. Subclass of ValueError; the message names \
         the offending input."
    );
}

/// The extension module `vmsoft._vmsoft`.
#[pymodule]
fn _vmsoft(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<periodic_box::PyBox>()?;
    m.add_class::<tessellation::PyTessellation>()?;
    m.add_class::<model::PyVoronoiModel>()?;
    m.add_class::<simulation::PySimulation>()?;
    m.add_class::<trajectory::PyTrajectory>()?;
    m.add_class::<run::PyRunSummary>()?;
    m.add_function(wrap_pyfunction!(run::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(run::resolve_scene, m)?)?;
    m.add_function(wrap_pyfunction!(run::example_scene, m)?)?;
    features::register(m)?;
    svm::register(m)?;
    analysis::register(m)?;
    m.add("GeometryError", py.get_type::<errors::GeometryError>())?;
    m.add("HEXAGON_SHAPE_INDEX", vmsoft_dynamics::HEXAGON_SHAPE_INDEX)?;
    m.add("GRID_BITS", vmsoft_geometry::GRID_BITS)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // Load NumPy's C API now, not at the first array a function returns:
    // loaded then, it runs Python code, where a Ctrl-C pending from the
    // long call before it raised, and the numpy crate panics on that.
    numpy::PyArray1::<f64>::zeros(py, 0, false);
    Ok(())
}
