#!/usr/bin/env bash
# The GPU checks of benchmarks/gpu_check.py on a machine whose Python already has PyTorch
# (CUDA) but not all of mvskit's dependencies, and no network.
#
#   bash benchmarks/gpu_check.sh --fetch    # here, with network: wheels into .whl/
#   bash benchmarks/gpu_check.sh [ARGS]     # there: install from .whl/, run the checks
#
# --fetch downloads, for CPython 3.12 on x86-64 (the GPU image's Python), the packages the
# image lacks (pydantic and what it needs, plyfile). The run installs them and the three
# distributions of this repository (no dependencies, no network) into /tmp/mvskit-site and
# runs gpu_check.py with ARGS, within five minutes.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
wheels="$root/.whl"
if [ "${1:-}" = "--fetch" ]; then
  mkdir -p "$wheels"
  grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> .git/info/exclude
  for spec in "pydantic==2.*" "pydantic-core" "annotated-types" "typing-inspection" "plyfile"; do
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
      --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
      --platform manylinux2014_x86_64 -d "$wheels" "$spec"
  done
  ls -la "$wheels"
  exit 0
fi
site=/tmp/mvskit-site
python=${PYTHON:-python3}
if [ -d "$wheels" ]; then
  "$python" -m pip install -q --no-index --no-deps --no-compile --upgrade --target "$site" "$wheels"/*.whl
fi
"$python" -m pip install -q --no-index --no-deps --no-build-isolation --no-compile --target "$site" \
  . plugins/icg plugins/baselines
export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1
timeout 300 "$python" benchmarks/gpu_check.py "$@"
