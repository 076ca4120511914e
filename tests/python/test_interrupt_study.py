"""Ctrl-C stops vmsoft.analyze part-way with KeyboardInterrupt and writes nothing."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import vmsoft

SCENE = {
    "system": {"n": 256, "p0": 3.8, "ka": 2.0, "kp": 2.0},
    "dynamics": {"temperature": 0.006, "dt": 0.02},
    "run": {"steps": 30000, "equilibrate": 500, "seed": 4},
    "output": {"every": 20, "record": ["positions", "t1"]},
}

SCRIPT = """
import signal, sys, time, vmsoft
signal.signal(signal.SIGINT, signal.default_int_handler)
print("started", flush=True)
t0 = time.time()
try:
    vmsoft.analyze(sys.argv[1], sys.argv[2], sys.argv[3], bootstrap=0)
except KeyboardInterrupt as e:
    print("interrupted after", time.time() - t0, e, flush=True)
    sys.exit(3)
print("finished after", time.time() - t0, flush=True)
"""


def test_sigint_stops_analyze(tmp_path: Path) -> None:
    run = tmp_path / "run.h5"
    vmsoft.simulate(SCENE, out=run)
    model = tmp_path / "model.json"
    vmsoft.train(run, model, per_class=200, quiet_window=20.0, C=0.1, folds=3)
    report = tmp_path / "report.json"
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(run), str(model), str(report)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "started"
    time.sleep(0.4)
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    waited = time.time() - sent
    assert proc.returncode == 3, (stdout, stderr)
    assert "interrupted" in stdout
    assert waited < 2.0, f"Ctrl-C took {waited:.2f} s to take effect"
    assert not report.exists(), "an interrupted analysis writes no report"
