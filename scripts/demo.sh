#!/usr/bin/env bash
# Set up (scripts/setup.sh), build vmsoft, and run a small version of the
# paper's study in demo/: two thermal runs of a 256-cell tissue at p0 = 3.75
# (T = 3e-3 and 4.5e-3, 1000 tau each), a softness model trained on the
# colder one with the paper's defaults (4000 + 4000 samples, 34 features,
# C by 10-fold cross-validation), an isoconfigurational ensemble, and the
# full analysis report, summarised from Python.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export VIRTUAL_ENV="$PWD/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
cargo build --release --quiet -p vmsoft-cli
maturin develop --release --quiet
vmsoft=./target/release/vmsoft
mkdir -p demo
$vmsoft simulate --example thermal > demo/scene.toml
for T in 0.003 0.0045; do
    $vmsoft simulate demo/scene.toml -o "demo/run_T$T.h5" --force \
        --set system.n=256 --set dynamics.temperature=$T --set dynamics.dt=0.02 \
        --set run.steps=50000 --set run.equilibrate=5000 --set output.every=50
done
$vmsoft train demo/run_T0.003.h5 -o demo/model.json --force
$vmsoft isoconf demo/run_T0.003.h5 --frames 250,500,750,1000 --replicas 20 --window 4 \
    -o demo/iso.h5 --force
$vmsoft analyze demo/run_T0.003.h5 demo/run_T0.0045.h5 --model demo/model.json \
    --iso demo/iso.h5 -o demo/report.json --force
python - <<'PY'
import vmsoft

report = vmsoft.load_report("demo/report.json")
r = report.to_dict()
cv = r["model"]["cross_validation"]
print(f"softness model: 10-fold CV accuracy {100 * cv['accuracy']:.1f} %, "
      f"rearranging recall {100 * cv['recall_rearranging']:.1f} %, C = {r['model']['c']:.3g}")
for g in r["groups"]:
    q = {x["name"]: x for x in g["quantities"]}
    frac = q["softness"]["information"]["information_fraction"]
    print(f"T = {g['effective_temperature']:.4g}: <P_R> = {g['mean_rate']:.4f}, "
          f"H_max = {g['h_max']:.4f}, I_S/H_max = {frac:.3f}, <S> = {g['mean_softness']:.3f}")
iso = r["isoconf"][0]
info = iso["information"]
print(f"isoconf ({iso['replicas']} replicas, {len(iso['frames'])} frames): "
      f"I_iso/H_max = {info['recommended_information'] / info['h_max']:.3f} "
      f"(plug-in {info['plug_in'] / info['h_max']:.3f})")
for name, ratio in iso["table"]["over_iso"]:
    print(f"  I_{name} / I_iso = {ratio:.3f}")
for c in iso["correlations"]:
    p = c["pearson"]
    print(f"  Pearson(P_R^iso, {c['name']}) = {p['value']:.3f} +- {p['bootstrap_error']:.3f}")
PY
echo "demo: outputs in demo/ (report schema: docs/report.md)"
