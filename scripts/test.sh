#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run every check and test of vmsoft:
# formatting, lints, Rust unit/integration/doc tests, the Python extension
# build and the Python test suite. This is exactly what CI runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh

export VIRTUAL_ENV="$PWD/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"

echo "== cargo fmt";    cargo fmt --all -- --check
echo "== cargo clippy"; cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "== cargo test";   cargo test --workspace --quiet
# The known-answer run again under other kernels: vmsoft must give the same
# bits whichever build of each kernel runs.
known_answer() {
  local out
  out=$(env "$@" cargo test -p vmsoft-dynamics --test dynamics --quiet -- --exact \
    normals_and_active_runs_are_the_same_on_every_machine 2>&1) || { echo "$out"; return 1; }
  echo "$out"
  grep -q "1 passed" <<<"$out"
}
echo "== same bits without FMA"     # glibc's SSE2 math; vmsoft must not notice
known_answer GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F
echo "== same bits with four lanes" # the AVX2 kernels where AVX-512 would run
known_answer VMSOFT_SIMD=avx2
echo "== same bits without AVX2"    # the portable kernels
known_answer VMSOFT_SIMD=baseline
echo "== python build"; maturin develop --release --quiet
echo "== ruff";         ruff check python tests/python benches scripts && ruff format --check python tests/python benches scripts
echo "== pytest";       pytest -q tests/python
