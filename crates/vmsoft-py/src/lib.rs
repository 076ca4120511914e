//! Python bindings of vmsoft: the extension module `vmsoft._vmsoft`.
//!
//! Three classes wrap the Rust pipeline, freud-style:
//!
//! * `Box` ([`periodic_box`]): the rectangular torus and its exact coordinate grid;
//! * `Tessellation` ([`tessellation`]): the exact periodic Voronoi tessellation of a
//!   point set, with its cell areas, perimeters, neighbours and polygons;
//! * `VoronoiModel` ([`model`]): the energy
//!   `E = sum_i [kA/2 (A_i - A0_i)^2 + kP/2 (P_i - P0_i)^2]` and forces `F_i = -dE/dr_i`.
//!
//! Every computation runs with the GIL released. Errors of the Rust crates
//! become Python exceptions carrying the Rust message: geometry errors raise
//! `vmsoft.GeometryError` (a `ValueError`), parameter errors raise `ValueError`.

use pyo3::prelude::*;

mod convert;
mod model;
mod periodic_box;
mod tessellation;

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
    m.add("GeometryError", py.get_type::<errors::GeometryError>())?;
    m.add("HEXAGON_SHAPE_INDEX", vmsoft_dynamics::HEXAGON_SHAPE_INDEX)?;
    m.add("GRID_BITS", vmsoft_geometry::GRID_BITS)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
