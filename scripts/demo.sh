#!/usr/bin/env bash
# The main job: sets up .venv (if needed), then runs the most complete pipeline available.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
exec .venv/bin/mvskit demo "$@"
