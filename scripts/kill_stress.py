"""Kill `vmsoft simulate` with SIGKILL at random moments, many times over.

After every kill the trajectory must open with h5py and read whole, and
`--resume` must finish the run with a file identical, dataset by dataset, to
an uninterrupted run. A frame is written and flushed every step, so that
kills land inside HDF5 writes and flushes as often as possible.

    .venv/bin/python scripts/kill_stress.py [TRIALS] [--vmsoft target/release/vmsoft]

Prints one line per failure and a summary; exits non-zero on any failure.
"""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

SCENE = """
[system]
n = 64
p0 = 3.8
[dynamics]
kind = "thermal"
temperature = 0.01
dt = 0.01
[run]
steps = 6000
seed = 3
[output]
every = 1
record = ["positions", "energy", "t1"]
[checkpoint]
every = 37
"""


def datasets(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of the file, read whole."""
    found: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(
            lambda name, obj: (
                found.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None
            )
        )
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trials", type=int, nargs="?", default=50)
    parser.add_argument("--vmsoft", default="target/release/vmsoft")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    work = Path(tempfile.mkdtemp(prefix="kill-stress-"))
    scene = work / "scene.toml"
    scene.write_text(SCENE)

    def simulate(out: Path, *extra: str) -> subprocess.Popen:
        return subprocess.Popen(
            [args.vmsoft, "simulate", str(scene), "-o", str(out), "--quiet", *extra],
            stderr=subprocess.PIPE,
        )

    reference_path = work / "reference.h5"
    clock = time.monotonic()
    done = simulate(reference_path)
    if done.wait() != 0:
        print(done.stderr.read().decode(), file=sys.stderr)
        return 1
    run_seconds = time.monotonic() - clock
    reference = datasets(reference_path)
    failures = kills = missed = 0
    for trial in range(args.trials):
        out = work / f"trial{trial}.h5"
        extra: tuple[str, ...] = ()
        for _ in range(3):
            child = simulate(out, *extra)
            time.sleep(rng.uniform(0.02, 0.8) * run_seconds)
            if child.poll() is None:
                child.kill()
                kills += child.wait() == -9
            else:
                missed += 1  # the run had finished: not a kill
            # A kill before the first checkpoint leaves nothing to resume.
            checkpointed = Path(f"{out}.ckpt").exists()
            extra = ("--resume",) if checkpointed else ("--force",)
            if out.exists():
                try:
                    datasets(out)
                except Exception as error:
                    failures += 1
                    print(f"trial {trial}: unreadable after a kill: {error}")
        finish = simulate(out, *extra)
        if finish.wait() != 0:
            failures += 1
            message = finish.stderr.read().decode().strip()
            print(f"trial {trial}: the last run failed: {message}")
            continue
        got = datasets(out)
        if got.keys() != reference.keys() or any(
            not np.array_equal(got[k], reference[k]) for k in reference
        ):
            failures += 1
            print(f"trial {trial}: differs from the uninterrupted run")
        out.unlink()
        Path(f"{out}.ckpt").unlink()
    print(
        f"{args.trials} trials: {kills} SIGKILLs of a running simulation, {missed} launches "
        f"that had finished before their kill (run of {run_seconds:.2f} s): {failures} failures"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
