"""The recorder on real envs, checked with LeRobot's own readers and tools."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_ddpm_head.envs.configs import config_for_task
from lerobot_ddpm_head.recording.recorder import DatasetExistsError, RecordingSummary, record_dataset

BIN = Path(sys.executable).parent
ENV = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "ring"
    s = RecordingSummary()
    record_dataset(
        "PointMaze_Ring-v3",
        n_episodes=4,
        root=root,
        repo_id="t/ring",
        seed=10,
        action_noise=0.1,
        progress=False,
        summary=s,
    )
    return root, s


@pytest.fixture(scope="module")
def push_cam(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "push"
    record_dataset("FetchPush-v4", n_episodes=2, root=root, repo_id="t/push", obs_type="pixels_state", progress=False)
    return root


def episode(ds, e):
    idx = ds.meta.episodes[e]
    rows = ds.hf_dataset.select(range(idx["dataset_from_index"], idx["dataset_to_index"]))
    return {
        k: torch.stack(list(rows[k])) if k != "task_index" else rows[k]
        for k in ("observation.state", "observation.environment_state", "action", "next.success", "episode_seed")
    }


def test_dataset_loads_with_declared_features(ring):
    root, summary = ring
    ds = LeRobotDataset("t/ring", root=root)
    cfg = config_for_task("PointMaze_Ring-v3")
    assert ds.num_episodes == 4 and summary.saved == 4 and ds.fps == cfg.fps == 50
    for key, ft in cfg.dataset_features().items():
        assert ds.meta.features[key]["names"] == ft["names"] and tuple(ds.meta.features[key]["shape"]) == ft["shape"]
    assert ds.meta.features["observation.state"]["names"] == ["x", "y", "vx", "vy"]
    assert ds[0]["task"] == "Drive the ball around the pillar to the goal."
    st = ds.meta.stats["observation.state"]
    assert st["mean"].shape == (4,) and (st["std"] > 0).all()
    assert "observation.image" not in ds.meta.features


def test_video_camera_dataset(push_cam):
    ds = LeRobotDataset("t/push", root=push_cam)
    assert ds.meta.video_keys == ["observation.image"]
    frame = ds[10]["observation.image"]
    assert frame.shape == (3, 96, 96) and frame.dtype == torch.float32 and frame.std() > 0.02
    assert list((push_cam / "videos").rglob("*.mp4"))


@pytest.mark.parametrize("which", ["ring", "push_cam"])
def test_replay_recorded_actions_reproduces_states(which, request):
    root = request.getfixturevalue(which)
    root = root[0] if isinstance(root, tuple) else root
    ds = LeRobotDataset("t/ring" if which == "ring" else "t/push", root=root)
    cfg = config_for_task("PointMaze_Ring-v3" if which == "ring" else "FetchPush-v4")
    env = cfg.make()
    for e in range(ds.num_episodes):
        ep = episode(ds, e)
        obs, _ = env.reset(seed=int(ep["episode_seed"][0]))
        n = len(ep["action"])
        for t in range(n):
            np.testing.assert_allclose(obs["agent_pos"], ep["observation.state"][t].numpy(), atol=1e-6)
            np.testing.assert_allclose(
                obs["environment_state"], ep["observation.environment_state"][t].numpy(), atol=1e-6
            )
            obs, _, term, trunc, info = env.step(ep["action"][t].numpy())
        assert info["is_success"] == bool(ep["next.success"][-1]) and (term or trunc)
    env.close()


def test_clean_action_labels_record_the_experts_correction_along_the_noisy_path(ring, tmp_path):
    """Same seeds and noise: the robot goes the same way, but each frame is labelled with the expert's action."""
    noisy_root, _ = ring
    record_dataset(
        "PointMaze_Ring-v3",
        n_episodes=4,
        root=tmp_path / "clean",
        repo_id="t/ring_clean",
        seed=10,
        action_noise=0.1,
        record_noisy_actions=False,
        progress=False,
    )
    noisy = LeRobotDataset("t/ring", root=noisy_root)
    clean = LeRobotDataset("t/ring_clean", root=tmp_path / "clean")
    for e in range(4):
        a, b = episode(noisy, e), episode(clean, e)
        torch.testing.assert_close(a["observation.state"], b["observation.state"], rtol=0, atol=0)
        diff = a["action"] - b["action"]  # the executed noise, clipped to the action box
        assert 0.05 < float(diff.std()) < 0.12, float(diff.std())
        assert float(b["action"].abs().max()) <= 1.0


def test_cli_refuses_clean_action_labels_without_noise():
    out = subprocess.run(
        [str(BIN / "ddpm-head-record"), "--task", "PointMaze_Ring-v3", "--record-clean-actions"],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert out.returncode != 0 and "add --action-noise" in out.stderr.strip().splitlines()[-1]


def test_refuses_overwrite_then_overwrites_and_appends(tmp_path):
    root = tmp_path / "reach"
    record_dataset("FetchReach-v4", n_episodes=1, root=root, progress=False)
    with pytest.raises(DatasetExistsError, match="already exists: pass overwrite=True"):
        record_dataset("FetchReach-v4", n_episodes=1, root=root, progress=False)
    record_dataset("FetchReach-v4", n_episodes=2, root=root, append=True, progress=False)
    ds = LeRobotDataset("local/FetchReach-v4", root=root)
    assert ds.num_episodes == 3 and ds.num_frames == 150
    seeds = [int(episode(ds, e)["episode_seed"][0]) for e in range(3)]
    assert seeds == [0, 1, 2]  # append continues after the largest recorded seed
    with pytest.raises(ValueError, match="cannot append"):
        record_dataset(
            "FetchPush-v4", n_episodes=1, root=root, append=True, repo_id="local/FetchReach-v4", progress=False
        )
    record_dataset("FetchReach-v4", n_episodes=1, root=root, overwrite=True, progress=False)
    assert LeRobotDataset("local/FetchReach-v4", root=root).num_episodes == 1


def test_only_success_keeps_successful_episodes(tmp_path):
    s = RecordingSummary()
    ds = record_dataset(
        "PointMaze_Ring-v3",
        n_episodes=2,
        root=tmp_path / "r",
        episode_length=84,
        only_success=True,
        max_attempts=12,
        progress=False,
        summary=s,
    )
    ds = LeRobotDataset("local/PointMaze_Ring-v3", root=tmp_path / "r")
    assert all(bool(episode(ds, e)["next.success"][-1]) for e in range(ds.num_episodes))
    assert s.attempted >= s.saved == ds.num_episodes


def test_stats_feed_lerobot_normaliser(ring):
    from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.processor import NormalizerProcessorStep

    ds = LeRobotDataset("t/ring", root=ring[0])
    step = NormalizerProcessorStep(
        features={"observation.state": PolicyFeature(FeatureType.STATE, (4,))},
        norm_map={FeatureType.STATE: NormalizationMode.MEAN_STD},
        stats=ds.meta.stats,
    )
    states = torch.stack([ds[i]["observation.state"] for i in range(len(ds))])
    normed = step._normalize_observation({"observation.state": states}, inverse=False)["observation.state"]
    assert normed.mean(0).abs().max() < 1e-3 and (normed.std(0) - 1).abs().max() < 0.05


def test_lerobot_dataset_viz_saves_rrd(ring, tmp_path):
    pytest.importorskip("rerun", reason="lerobot-dataset-viz needs rerun-sdk (pip install 'lerobot[viz]')")
    out = subprocess.run(
        [
            str(BIN / "lerobot-dataset-viz"),
            "--repo-id",
            "t/ring",
            "--root",
            str(ring[0]),
            "--episode-index",
            "0",
            "--save",
            "1",
            "--output-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        env=ENV,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert list(tmp_path.glob("*.rrd"))


def test_push_to_hub_uploads_the_dataset_folder(ring, monkeypatch, tmp_path):
    import huggingface_hub
    from huggingface_hub import repocard

    calls = []
    monkeypatch.setattr(huggingface_hub.HfApi, "create_repo", lambda self, **kw: calls.append(("create", kw)))
    monkeypatch.setattr(huggingface_hub.HfApi, "upload_folder", lambda self, **kw: calls.append(("upload", kw)))
    monkeypatch.setattr(huggingface_hub.HfApi, "delete_tag", lambda self, *a, **kw: None)
    monkeypatch.setattr(huggingface_hub.HfApi, "create_tag", lambda self, *a, **kw: calls.append(("tag", kw)))
    monkeypatch.setattr(repocard.RepoCard, "push_to_hub", lambda self, **kw: calls.append(("card", kw)))
    root = tmp_path / "hub"
    record_dataset(
        "FetchReach-v4", n_episodes=1, root=root, repo_id="me/reach", push_to_hub=True, private=True, progress=False
    )
    kinds = [c[0] for c in calls]
    assert kinds == ["create", "upload", "card", "tag"]
    assert calls[0][1]["repo_id"] == "me/reach" and calls[0][1]["private"] is True
    assert Path(calls[1][1]["folder_path"]) == root and (root / "meta" / "info.json").exists()


def test_cli_help_and_bad_input():
    out = subprocess.run([str(BIN / "ddpm-head-record"), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--only-success" in out.stdout and "--append" in out.stdout
    out = subprocess.run(
        [str(BIN / "ddpm-head-record"), "--task", "FetchSlide-v4", "--root", "/nonexistent/x"],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert out.returncode == 2 and out.stderr.strip().splitlines()[-1].startswith("error: No scripted expert")


def test_ctrl_c_leaves_a_loadable_dataset_of_complete_episodes(tmp_path):
    root = tmp_path / "int"
    proc = subprocess.Popen(
        [
            str(BIN / "ddpm-head-record"),
            "--task",
            "FetchReach-v4",
            "--episodes",
            "100000",
            "--root",
            str(root),
            "--no-progress",
        ],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    # wait until a few episodes exist (each saved episode writes its parquet data file chunk)
    while time.time() < deadline and not list((root / "data").rglob("*.parquet")) if root.exists() else True:
        time.sleep(0.5)
        if time.time() > deadline:
            break
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err
    ds = LeRobotDataset("local/FetchReach-v4", root=root)
    assert ds.num_episodes >= 1
    lengths = [ds.meta.episodes[e]["length"] for e in range(ds.num_episodes)]
    assert set(lengths) == {50} and ds.num_frames == 50 * ds.num_episodes
