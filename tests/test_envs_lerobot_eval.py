"""`lerobot-eval --env.type=pointmaze|fetch ...` on our envs with LeRobot's own (untrained) ACT policy."""

import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("env_type,task", [("pointmaze", "PointMaze_Ring-v3"), ("fetch", "FetchPush-v4")])
def test_lerobot_eval_runs_on_our_env(tmp_path, env_type, task):
    from helpers import save_tiny_act

    from lerobot_ddpm_head.recording.recorder import record_dataset

    record_dataset(task, n_episodes=2, root=tmp_path / "ds", repo_id="t/ring", progress=False)
    out = save_tiny_act(tmp_path / "ds", "t/ring", tmp_path / "policy", chunk_size=10)
    res = subprocess.run(
        [
            str(Path(sys.executable).parent / "lerobot-eval"),
            f"--policy.path={out}",
            f"--env.type={env_type}",
            f"--env.task={task}",
            "--env.episode_length=40",
            "--eval.n_episodes=2",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ},
    )
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    agg = info.get("overall", info.get("aggregated", {}))
    assert "pc_success" in json.dumps(info) and agg is not None
    assert list((tmp_path / "eval" / "videos").rglob("*.mp4"))  # lerobot-eval renders our env for videos
