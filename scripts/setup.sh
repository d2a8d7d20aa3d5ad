#!/usr/bin/env bash
# Creates (or refreshes) the project environment in .venv/ at the repository root:
# the system library open3d needs, PyTorch pinned so pip takes the local wheels,
# and the three distributions (mvskit, mvskit-icg, mvskit-baselines) editable with dev tools.
# Idempotent: a stamp of the packaging files skips the work when nothing changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
python="${PYTHON:-python3}"

stamp_src() {
  cat pyproject.toml plugins/icg/pyproject.toml plugins/baselines/pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1
}

ensure_libusb() {
  # grep reads all of ldconfig's output: with -q it would stop early and pipefail would
  # count ldconfig's broken pipe as "not installed"
  if ldconfig -p 2>/dev/null | grep 'libusb-1.0.so.0' >/dev/null; then return; fi
  echo "[setup] installing libusb-1.0-0 (needed by open3d)"
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq libusb-1.0-0 >/dev/null
}

ensure_libusb

want="$(stamp_src)"
if [ -x "$venv/bin/python" ] && [ "$(cat "$venv/.mvskit-stamp" 2>/dev/null)" = "$want" ]; then
  exit 0
fi

echo "[setup] creating environment in $venv"
[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
pip=("$venv/bin/python" -m pip install --disable-pip-version-check -q)
# Pin torch and torchvision together: timm needs torchvision, and an unpinned
# request lets pip wander to another (multi-gigabyte) build.
# (the braces keep grep's "nothing left" status from hiding a pip failure)
"${pip[@]}" "torch==2.14.1" "torchvision==0.29.1" 2>&1 | { grep -v 'is ignored' || true; }
"${pip[@]}" -e ".[dev]" -e plugins/icg -e plugins/baselines 2>&1 | { grep -v 'is ignored' || true; }
# The ONNX tools have wheels for every platform mvskit supports; pycolmap may not: without
# it everything but `mvskit sfm` works, and that command says what is missing.
"${pip[@]}" -e ".[onnx]" 2>&1 | { grep -v 'is ignored' || true; }
"${pip[@]}" -e ".[sfm]" 2>&1 | { grep -v 'is ignored' || true; } \
  || echo "[setup] pycolmap is not available here: \`mvskit sfm\` will not run" >&2
# triton is torch.compile's GPU code generator, which mvskit does not use; the ICG plugin's
# timm import would load it through torchvision (~80 MB resident per process, 0.9 GB disk).
"$venv/bin/python" -m pip uninstall -y -q triton 2>/dev/null || true
"$venv/bin/python" -c "import mvskit, mvskit_icg, mvskit_baselines, open3d, timm, numba, pytest, hypothesis" \
  || { echo "[setup] environment check failed" >&2; exit 1; }
echo "$want" > "$venv/.mvskit-stamp"
echo "[setup] done"
