#!/usr/bin/env bash
# The test command: set up the project's venv (Python >= 3.12, found by itself) and run the whole suite on CPU.
#   bash scripts/run_tests.sh [extra pytest args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$(bash "$ROOT/scripts/bootstrap.sh" | tail -n 1)"
cd "$ROOT"
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 WANDB_MODE=disabled
exec "$PY" -m pytest -q -p no:cacheprovider --durations=15 "$@" tests
