"""Shared helpers for the vmsoft Python tests."""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
import vmsoft


def random_configuration(
    n: int, seed: int, aspect: float = 1.0, density: float = 1.0
) -> tuple[np.ndarray, vmsoft.Box]:
    """``n`` uniform random points in a box of area ``n / density`` and ratio ``lx/ly = aspect``."""
    area = n / density
    box = vmsoft.Box(np.sqrt(area * aspect), np.sqrt(area / aspect))
    rng = np.random.default_rng(seed)
    points = rng.uniform(0.0, 1.0, size=(n, 2)) * [box.lx, box.ly]
    return points, box


@pytest.fixture
def config64() -> tuple[np.ndarray, vmsoft.Box]:
    return random_configuration(64, seed=7)


def interrupt_after_line(
    args: list[str], line: str, delay: float, timeout: float = 60.0
) -> tuple[int, str, str, float]:
    """Start ``args``, wait for it to print ``line``, sleep ``delay``, send SIGINT.

    Returns the exit code, the rest of stdout, stderr, and the seconds from the
    signal to the exit. A child still running ``timeout`` seconds after the
    signal is killed and the test fails.
    """
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == line
    time.sleep(delay)
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError(f"Ctrl-C did not stop the child within {timeout} s") from None
    return proc.returncode, stdout, stderr, time.time() - sent
