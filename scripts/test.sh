#!/usr/bin/env bash
# Sets up .venv (if needed), checks lint, format and types, then runs the whole test suite
# (the import-layer contract is one of its tests). Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
echo "[test] ruff check, ruff format --check, mypy"
.venv/bin/ruff check mvskit plugins tests benchmarks
.venv/bin/ruff format --check mvskit plugins tests benchmarks
.venv/bin/mypy
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# the property tests once more with a fresh random seed (printed; replay with HYPOTHESIS_SEED)
echo "[test] property tests, randomised profile"
HYPOTHESIS_PROFILE=random .venv/bin/python -m pytest -p no:xdist -q \
  tests/property tests/unit/test_warping_oracle.py tests/oracles/test_sphere_oracle.py
# loadgroup: tests that share an expensive module fixture (the ONNX exports) stay on one
# worker, which builds it once
exec .venv/bin/python -m pytest -n "${MVSKIT_TEST_WORKERS:-2}" --dist loadgroup "$@"
