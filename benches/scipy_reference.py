"""Baseline for docs/benchmarks.md: scipy's Qhull on a padded periodic point
set (what a Python user would write) against vmsoft.Tessellation, same points.

Run: .venv/bin/python benches/scipy_reference.py
"""

import time

import numpy as np
import vmsoft
from scipy.spatial import Delaunay


def padded(points: np.ndarray, side: float, band: float) -> np.ndarray:
    """Points plus their periodic images within `band` of the box."""
    images = [points + side * np.array([dx, dy]) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    allp = np.concatenate(images)
    keep = np.all((allp > -band) & (allp < side + band), axis=1)
    return allp[keep]


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    rng = np.random.default_rng(1)
    print("| N | scipy Delaunay (padded) | vmsoft Tessellation (Python) | ratio |")
    print("| --- | --- | --- | --- |")
    for n in (1_000, 10_000, 100_000):
        side = np.sqrt(n)
        pts = rng.uniform(0, side, size=(n, 2))
        pad = padded(pts, side, 3.0)
        box = vmsoft.Box.square(side)
        repeats = 20 if n <= 10_000 else 5
        t_scipy = median_time(lambda pad=pad: Delaunay(pad), repeats)
        t_vmsoft = median_time(lambda pts=pts, box=box: vmsoft.Tessellation(pts, box), repeats)
        ratio = t_scipy / t_vmsoft
        print(f"| {n} | {t_scipy * 1e3:.2f} ms | {t_vmsoft * 1e3:.2f} ms | {ratio:.1f}x |")


if __name__ == "__main__":
    main()
