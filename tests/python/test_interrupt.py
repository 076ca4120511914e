"""Ctrl-C stops vmsoft.simulate with a checkpoint; resuming gives the same file."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import vmsoft
from conftest import interrupt_after_line

SCENE = {
    "system": {"n": 256, "p0": 3.8},
    "dynamics": {"temperature": 0.004},
    "run": {"steps": 40000, "seed": 2},
    "output": {"every": 2000},
    "checkpoint": {"every": 100000},
}

SCRIPT = """
import signal, sys, vmsoft
# A child of a non-interactive shell may start with SIGINT ignored.
signal.signal(signal.SIGINT, signal.default_int_handler)
scene = {scene!r}
try:
    vmsoft.simulate(scene, out=sys.argv[1], threads={threads!r})
except KeyboardInterrupt as e:
    print("interrupted:", e)
    sys.exit(3)
"""


@pytest.mark.parametrize("threads", [None, 2])
def test_sigint_checkpoints_and_resume_matches(tmp_path: Path, threads: int | None) -> None:
    # With `threads` the run goes to a pool of its own; the signal must still land.
    reference = tmp_path / "reference.h5"
    vmsoft.simulate(SCENE, out=reference)
    out = tmp_path / "interrupted.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT.format(scene=SCENE, threads=threads), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Wait until the run is under way (the trajectory exists), then interrupt.
    deadline = time.time() + 60
    while not out.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 3, (stdout, stderr)
    assert "resume=True" in stdout
    assert Path(str(out) + ".ckpt").exists()
    # The stopped file is complete up to the stop, T1 log included (it held
    # only whole chunks of 4096 events, so a short run's log looked empty).
    h5py = pytest.importorskip("h5py")
    with h5py.File(out, "r") as f:
        complete = int(f.attrs["t1_complete_steps"])
        stopped_steps = f["t1/step"][:]
    with vmsoft.Trajectory(out) as stopped, vmsoft.Trajectory(reference) as whole:
        assert complete >= stopped.steps[-1]
        np.testing.assert_array_equal(stopped_steps, whole.t1["step"][whole.t1["step"] < complete])
        assert len(stopped_steps) > 0
    vmsoft.simulate(SCENE, out=out, resume=True)
    with vmsoft.Trajectory(reference) as a, vmsoft.Trajectory(out) as b:
        assert len(a) == len(b) == 21
        for k in range(len(a)):
            np.testing.assert_array_equal(a.positions(k), b.positions(k))
        for key in ("step", "cells"):
            np.testing.assert_array_equal(a.t1[key], b.t1[key])


STEP_SCRIPT = """
import signal, sys
import numpy as np
import vmsoft
signal.signal(signal.SIGINT, signal.default_int_handler)
side = 64  # 4096 cells: each step's passes run on the thread pool
box = vmsoft.Box.square(side)
grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2) + 0.5
points = grid + 0.05 * np.random.default_rng(1).standard_normal(grid.shape)
sim = vmsoft.Simulation(points, box, vmsoft.VoronoiModel(box, p0=3.8), temperature=0.004)
print("ready", flush=True)
try:
    sim.step(10**9)
except KeyboardInterrupt:
    print("interrupted at step", sim.step_count, flush=True)
    sys.exit(3)
"""


def test_sigint_stops_a_long_step_call() -> None:
    # The steps run on the pool's workers; the signal must still reach Python.
    code, stdout, stderr, waited = interrupt_after_line(
        [sys.executable, "-c", STEP_SCRIPT], "ready", delay=1.0, timeout=30.0
    )
    assert code == 3, (stdout, stderr)
    assert waited < 10, "the interrupt took too long to land"
    step = int(stdout.split()[-1])
    assert 0 < step < 10**9
