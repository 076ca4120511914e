"""Ctrl-C stops vmsoft.analyze and the SVM calls part-way with KeyboardInterrupt."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import vmsoft
from conftest import interrupt_after_line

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
    code, stdout, stderr, waited = interrupt_after_line(
        [sys.executable, "-c", SCRIPT, str(run), str(model), str(report)], "started", delay=0.4
    )
    assert code == 3, (stdout, stderr)
    assert "interrupted" in stdout
    assert waited < 2.0, f"Ctrl-C took {waited:.2f} s to take effect"
    assert not report.exists(), "an interrupted analysis writes no report"


SVM_SCRIPT = """
import signal, sys, time
import numpy as np
import pytest
import vmsoft
signal.signal(signal.SIGINT, signal.default_int_handler)
rng = np.random.default_rng(0)
X = rng.normal(size=(20000, 34))
y = (X[:, 0] + 2.0 * rng.normal(size=20000)) > 0  # overlapping classes: a slow fit
calls = {
    "fit": lambda: vmsoft.LinearSVM(C=100.0, tol=1e-12, max_iter=10**6).fit(X, y),
    "cross_validate": lambda: vmsoft.cross_validate(X, y, C=100.0, tol=1e-12, max_iter=10**6),
}
print("started", flush=True)
t0 = time.time()
try:
    calls[sys.argv[1]]()
except KeyboardInterrupt as e:
    print("interrupted after", time.time() - t0, e, flush=True)
    sys.exit(3)
print("finished after", time.time() - t0, flush=True)
"""


@pytest.mark.parametrize("call", ["fit", "cross_validate"])
def test_sigint_stops_a_long_svm_fit(call: str) -> None:
    # The solver ran to its end (27 s for this fit) before Ctrl-C took effect.
    code, stdout, stderr, waited = interrupt_after_line(
        [sys.executable, "-c", SVM_SCRIPT, call], "started", delay=0.5
    )
    assert code == 3, (stdout, stderr)
    assert "interrupted" in stdout and "stopped before it finished" in stdout
    assert waited < 2.0, f"Ctrl-C took {waited:.2f} s to take effect"
