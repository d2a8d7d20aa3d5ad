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
exec .venv/bin/python -m pytest -n "${MVSKIT_TEST_WORKERS:-2}" "$@"
