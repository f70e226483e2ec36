#!/usr/bin/env bash
# The main job, on a fresh machine: set up the venv, record demonstrations, train ddpm_head with lerobot-train,
# evaluate with lerobot-eval, and print the success rate and where everything is.
#   bash scripts/main.sh [--task FetchReach-v4] [--steps N] [--episodes N] [--eval-episodes N]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$(bash "$ROOT/scripts/bootstrap.sh" | tail -n 1)"
cd "$ROOT"
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE="${HF_HUB_OFFLINE:-1}" WANDB_MODE="${WANDB_MODE:-disabled}"
exec "$PY" "$ROOT/scripts/main_job.py" "$@"
