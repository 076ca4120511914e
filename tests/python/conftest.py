"""Shared helpers for the vmsoft Python tests."""

from __future__ import annotations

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
