#!/usr/bin/env bash
# The test command: set up the project's venv (Python >= 3.12, found by itself), check the layout with ruff,
# and run the whole suite on CPU.
#   bash scripts/run_tests.sh [extra pytest args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$(bash "$ROOT/scripts/bootstrap.sh" | tail -n 1)"
RUFF="$(dirname "$PY")/ruff"
cd "$ROOT"
# The formatter owns the layout ([tool.ruff] in pyproject.toml): `ruff format . && ruff check --fix .` applies it.
if ! "$RUFF" format --check --quiet . || ! "$RUFF" check --quiet .; then
    echo "error: the files above are not in ruff's layout; run '$RUFF format . && $RUFF check --fix .' and commit." >&2
    exit 1
fi
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 WANDB_MODE=disabled
exec "$PY" -m pytest -q -p no:cacheprovider --durations=15 "$@" tests
