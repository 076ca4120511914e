"""A run on a disk that fills up: it stops before a write, never inside one.

HDF5 does not report every failed write when it happens (on a full tmpfs a
run went on "writing" hundreds of frames into holes), so the writer takes the
disk space for each write first. These tests fill a small tmpfs, which needs
root (the CI container runs as root); elsewhere they are skipped.
"""

from __future__ import annotations

import errno
import os
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
import vmsoft

SCENE = {
    "system": {"n": 256, "p0": 3.75, "init": "random"},
    "dynamics": {"kind": "thermal", "temperature": 0.002, "dt": 0.01},
    "run": {"steps": 4000, "equilibrate": 0, "seed": 3},
    "output": {"every": 5, "record": ["positions", "energy", "t1"]},
}


def _mount(point: Path, kib: int, remount: bool = False) -> bool:
    options = f"remount,size={kib}k" if remount else f"size={kib}k"
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)],
        capture_output=True,
    )
    return done.returncode == 0


@pytest.fixture
def small_disk(tmp_path: Path):
    """A directory on a fresh tmpfs; the test sets its size with the returned function."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    point = tmp_path / "disk"
    point.mkdir()
    mounted = []

    def resize(kib: int) -> Path:
        if not _mount(point, kib, remount=bool(mounted)):
            pytest.skip("this machine does not allow mounting a tmpfs")
        mounted.append(kib)
        return point

    yield resize
    if mounted:
        subprocess.run(["umount", str(point)], check=True)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, np.ndarray]:
    """Every dataset of the uninterrupted run, by name."""
    out = tmp_path_factory.mktemp("reference") / "run.h5"
    vmsoft.simulate(SCENE, out, checkpoint={"every": 500})
    return _datasets(out)


def _datasets(path: Path) -> dict[str, np.ndarray]:
    values: dict[str, np.ndarray] = {}

    def keep(name: str, item) -> None:
        if isinstance(item, h5py.Dataset):
            values[name] = item[()]

    with h5py.File(path, "r") as f:
        f.visititems(keep)
    return values


# A checkpoint asks for more room than a frame, so with one after every frame
# (every 5 steps) it is the first write refused; with one every 2000 steps the
# frames meet the full disk first.
@pytest.mark.parametrize(
    ("kib", "checkpoint_every", "what"),
    [(1500, 2000, "for the next frame"), (1500, 5, "for a new checkpoint")],
)
def test_a_full_disk_stops_the_run_whole_and_resumable(
    small_disk, reference, kib: int, checkpoint_every: int, what: str
) -> None:
    disk = small_disk(kib)
    out = disk / "run.h5"
    with pytest.raises(OSError, match="no room on the disk") as caught:
        vmsoft.simulate(SCENE, out, checkpoint={"every": checkpoint_every})
    assert caught.value.errno == errno.ENOSPC
    assert what in str(caught.value)
    assert not (disk / "run.h5.ckpt-tmp").exists()
    # What the run stored before it stopped is the uninterrupted run's.
    stored = _datasets(out)
    frames = len(stored["frames/step"])
    assert 0 < frames < len(reference["frames/step"])
    for name in ("frames/step", "frames/positions", "frames/images", "frames/energy"):
        np.testing.assert_array_equal(stored[name], reference[name][:frames], err_msg=name)
    # With room again, the resumed run is the uninterrupted one.
    small_disk(64 * 1024)
    vmsoft.simulate(SCENE, out, checkpoint={"every": checkpoint_every}, resume=True)
    resumed = _datasets(out)
    assert resumed.keys() == reference.keys()
    for name, values in reference.items():
        np.testing.assert_array_equal(resumed[name], values, err_msg=name)


def test_a_full_disk_behind_a_symbolic_link_is_found(small_disk, tmp_path: Path) -> None:
    # The link's directory has room; the disk the writes go to has not.
    disk = small_disk(1500)
    link = tmp_path / "link.h5"
    link.symlink_to(disk / "run.h5")
    with pytest.raises(OSError, match="no room on the disk for the next frame") as caught:
        vmsoft.simulate(SCENE, link)
    assert caught.value.errno == errno.ENOSPC
    assert 0 < len(_datasets(disk / "run.h5")["frames/step"]) < 801
