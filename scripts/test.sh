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
echo "== same bits without FMA"   # glibc's SSE2 math; vmsoft must not notice
same_bits=$(GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F \
  cargo test -p vmsoft-dynamics --test dynamics --quiet -- --exact \
  normals_and_active_runs_are_the_same_on_every_machine 2>&1) || { echo "$same_bits"; exit 1; }
echo "$same_bits"
grep -q "1 passed" <<<"$same_bits"
echo "== same bits without AVX2"   # the portable build of the polygon kernel
same_bits=$(VMSOFT_SIMD=baseline \
  cargo test -p vmsoft-dynamics --test dynamics --quiet -- --exact \
  normals_and_active_runs_are_the_same_on_every_machine 2>&1) || { echo "$same_bits"; exit 1; }
echo "$same_bits"
grep -q "1 passed" <<<"$same_bits"
echo "== python build"; maturin develop --release --quiet
echo "== ruff";         ruff check python tests/python benches scripts && ruff format --check python tests/python benches scripts
echo "== pytest";       pytest -q tests/python
