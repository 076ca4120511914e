"""vmsoft.Trajectory on damaged, foreign and partial files."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import vmsoft

h5py = pytest.importorskip("h5py")


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("traj") / "small.h5"
    vmsoft.simulate(
        {"system": {"n": 64}, "run": {"steps": 100}, "output": {"every": 10}},
        out,
    )
    return out


def test_truncated_file(small_run: Path, tmp_path: Path) -> None:
    data = small_run.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 3])
    with pytest.raises(OSError, match=re.escape(str(cut))) as error:
        vmsoft.Trajectory(cut)
    # Said to be truncated, not locked (HDF5's "sblock" once passed for a lock).
    assert "truncated or not an HDF5 file" in str(error.value)
    assert "locked" not in str(error.value)


def test_not_hdf5(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("not an HDF5 file\n")
    with pytest.raises(OSError, match=re.escape(str(text))):
        vmsoft.Trajectory(text)


def test_foreign_hdf5(tmp_path: Path) -> None:
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["frames/positions"] = np.zeros((2, 3, 2))
        f.attrs["version"] = 1
    with pytest.raises(ValueError, match=r"foreign\.h5: not a vmsoft trajectory"):
        vmsoft.Trajectory(foreign)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"absent\.h5"):
        vmsoft.Trajectory(tmp_path / "absent.h5")


def test_missing_quantities(small_run: Path) -> None:
    t = vmsoft.Trajectory(small_run)
    with pytest.raises(ValueError, match="does not record polarization"):
        t.polarization(0)
    with pytest.raises(ValueError, match="does not record shape_index"):
        t.shape_index(0)


def test_positions_not_recorded(tmp_path: Path) -> None:
    out = tmp_path / "energy_only.h5"
    vmsoft.simulate(
        {"system": {"n": 64}, "run": {"steps": 20}, "output": {"record": ["energy"]}}, out
    )
    t = vmsoft.Trajectory(out)
    assert t.record == {"energy"}
    assert t.energy.shape == (len(t),)
    for call in (lambda: t.positions(0), lambda: t.images(0), lambda: t.frames):
        with pytest.raises(ValueError, match=r"does not record (positions|images)"):
            call()
    with pytest.raises(ValueError, match="does not record t1"):
        _ = t.t1


def test_frame_index(small_run: Path) -> None:
    t = vmsoft.Trajectory(small_run)
    assert len(t) == 11
    np.testing.assert_array_equal(t.positions(-11), t.positions(0))
    np.testing.assert_array_equal(t.positions(np.int64(-1)), t.positions(10))
    for bad in (11, -12):
        with pytest.raises(IndexError, match=f"frame {bad} out of range"):
            t.positions(bad)
        with pytest.raises(IndexError):
            t.unwrapped(bad)


def test_close(small_run: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy.h5"
    shutil.copy(small_run, copy)
    t = vmsoft.Trajectory(copy)
    assert not t.closed
    metadata = (t.n, t.box, t.dt, t.scene, t.record, t.effective_temperature, t.vmsoft_version)
    t.close()
    assert t.closed
    # Metadata stay available, every attribute of them; data access raises.
    assert t.n == 64 and len(t) == 11 and "n=64" in repr(t)
    after = (t.n, t.box, t.dt, t.scene, t.record, t.effective_temperature, t.vmsoft_version)
    assert after == metadata
    with pytest.raises(ValueError, match="closed"):
        t.positions(0)
    with pytest.raises(ValueError, match="closed"):
        _ = t.steps
    t.close()  # idempotent
