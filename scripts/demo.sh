#!/usr/bin/env bash
# Set up (scripts/setup.sh), build vmsoft, and run a small demo: a thermal
# Voronoi-model tissue (N = 256, p0 = 3.75) written to demo/run.h5, then a
# summary of the trajectory read back from Python.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export VIRTUAL_ENV="$PWD/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
cargo build --release --quiet -p vmsoft-cli
maturin develop --release --quiet
mkdir -p demo
./target/release/vmsoft simulate --example thermal > demo/scene.toml
./target/release/vmsoft simulate demo/scene.toml -o demo/run.h5 --force \
    --set system.n=256 --set run.steps=5000 --set run.equilibrate=500 --set output.every=500
python - <<'PY'
import h5py
import numpy as np

with h5py.File("demo/run.h5", "r") as f:
    n = int(f.attrs["n"])
    steps = f["frames/step"][:]
    energy = f["frames/energy"][:]
    cells = f["t1/cells"][:]
    print(f"demo/run.h5: N = {n}, {len(steps)} frames (steps {steps[0]}..{steps[-1]})")
    print(f"energy per cell: first {energy[0] / n:.5f}, last {energy[-1] / n:.5f}")
    print(f"T1 events logged: {len(cells)}; cells taking part: {len(np.unique(cells))}")
PY
