//! Fixtures shared by the integration tests of vmsoft-io.

// Each test binary uses only some of these.
#![allow(dead_code)]

use vmsoft_io::Header;

/// The header of a trajectory of 4 cells in a 2 x 2 box, dt = 0.01.
pub fn four_cell_header() -> Header {
    Header {
        scene: "[system]\nn = 4\n".into(),
        n: 4,
        box_size: [2.0, 2.0],
        dt: 0.01,
        effective_temperature: 0.0,
        cell_targets: None,
    }
}
