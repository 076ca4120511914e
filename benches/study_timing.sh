#!/usr/bin/env bash
# Wall time of the study commands on the demo's data (scripts/demo.sh makes
# demo/run_T0.003.h5 and demo/run_T0.0045.h5: N = 256, 1001 frames each):
# the median of REPEATS runs of each command, on all cores.
# Usage: bash benches/study_timing.sh [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
repeats=${1:-5}
vmsoft=./target/release/vmsoft
[ -f demo/run_T0.003.h5 ] || { echo "run scripts/demo.sh first" >&2; exit 1; }
out=$(mktemp -d)
median() { sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
time_it() {
    local name=$1; shift
    local t
    t=$(for _ in $(seq "$repeats"); do
        s=$(date +%s.%N); "$@" >/dev/null 2>&1; e=$(date +%s.%N)
        awk -v a="$s" -v b="$e" 'BEGIN {print b - a}'
    done | median)
    printf '%-60s %8.2f s\n' "$name" "$t"
}
time_it "train (4000+4000, C grid 9 x 10 folds, final fit)" \
    $vmsoft train demo/run_T0.003.h5 -o "$out/m.json" --force -q
time_it "train with --c 0.316 (10-fold CV + final fit)" \
    $vmsoft train demo/run_T0.003.h5 -o "$out/m2.json" --c 0.316 --force -q
time_it "analyze 1 run (1001 origins, relaxation, bootstrap 200)" \
    $vmsoft analyze demo/run_T0.003.h5 --model "$out/m.json" -o "$out/r.json" --force -q
time_it "analyze 2 runs + Arrhenius" \
    $vmsoft analyze demo/run_T0.003.h5 demo/run_T0.0045.h5 --model "$out/m.json" -o "$out/r.json" --force -q
time_it "isoconf 4 frames x 20 replicas x 4 tau (N = 256, dt = 0.02)" \
    $vmsoft isoconf demo/run_T0.003.h5 --frames 250,500,750,1000 --replicas 20 --window 4 -o "$out/iso.h5" --force -q
rm -rf "$out"
