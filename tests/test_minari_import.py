"""Minari -> LeRobotDataset on a Minari dataset made here from real env rollouts (no hub)."""

import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

minari = pytest.importorskip("minari")


def _make_minari(tmp_path, monkeypatch, task="PointMaze_UMaze-v3", n_eps=2, **make_kwargs):
    import gymnasium as gym
    import gymnasium_robotics
    from minari.data_collector import EpisodeBuffer

    gym.register_envs(gymnasium_robotics)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    env = gym.make(task, **make_kwargs)
    tmp_xml = getattr(env.unwrapped, "tmp_xml_file_path", None)  # upstream maze envs leave this behind
    if tmp_xml and os.path.exists(tmp_xml):
        os.remove(tmp_xml)
    buffers = []
    for ep in range(n_eps):
        obs, _ = env.reset(seed=ep)
        obs_list, acts, rews, terms, truncs, succ = [obs], [], [], [], [], [False]
        for _ in range(20):
            a = env.action_space.sample()
            obs, r, te, tr, info = env.step(a)
            obs_list.append(obs)
            acts.append(a)
            rews.append(r)
            terms.append(te)
            truncs.append(tr)
            succ.append(bool(info.get("success", info.get("is_success", False))))
        truncs[-1] = True
        if isinstance(obs_list[0], dict):
            observations = {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}
        else:
            observations = np.stack(obs_list)
        buffers.append(
            EpisodeBuffer(
                id=ep,
                seed=ep,
                observations=observations,
                actions=np.stack(acts),
                rewards=np.array(rews),
                terminations=np.array(terms),
                truncations=np.array(truncs),
                infos={"success": np.array(succ)[:, None]},
            )
        )
    dataset_id = f"test/{task.lower()}/random-v0"
    minari.create_dataset_from_buffers(dataset_id, buffers, env=env, data_format="arrow")  # no h5py
    return dataset_id, buffers


def test_import_pointmaze_maps_like_the_env(tmp_path, monkeypatch):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ddpm_head.recording.minari_import import import_minari

    dataset_id, buffers = _make_minari(tmp_path, monkeypatch)
    ds, cfg = import_minari(dataset_id, tmp_path / "out", "t/umaze", progress=False)
    assert (cfg.type, cfg.task) == ("pointmaze", "PointMaze_UMaze-v3")
    ds = LeRobotDataset("t/umaze", root=tmp_path / "out")
    assert ds.num_episodes == 2 and ds.num_frames == 40
    assert ds.meta.features["observation.state"]["names"] == ["x", "y", "vx", "vy"]
    first = ds[0]
    np.testing.assert_allclose(
        first["observation.state"].numpy(), buffers[0].observations["observation"][0], rtol=1e-6, atol=1e-6
    )
    np.testing.assert_allclose(
        first["observation.environment_state"].numpy(), buffers[0].observations["desired_goal"][0], rtol=1e-6
    )
    np.testing.assert_allclose(first["action"].numpy(), buffers[0].actions[0], rtol=1e-6)


def test_import_flat_adroit_and_cli(tmp_path, monkeypatch):
    dataset_id, buffers = _make_minari(tmp_path, monkeypatch, task="AdroitHandPen-v1", n_eps=1)
    out = subprocess.run(
        [
            str(Path(sys.executable).parent / "ddpm-head-import-minari"),
            dataset_id,
            "--root",
            str(tmp_path / "pen"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ},
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "--env.type=adroit --env.task=AdroitHandPen-v1" in out.stdout


def test_unmappable_dataset_is_one_line_error(tmp_path, monkeypatch):
    from lerobot_ddpm_head.recording.minari_import import UnmappableDatasetError, import_minari

    dataset_id, _ = _make_minari(tmp_path, monkeypatch, n_eps=1)
    with pytest.raises(UnmappableDatasetError, match="cannot map observations") as e:
        import_minari(dataset_id, tmp_path / "bad", task="FetchPush-v4", progress=False)
    assert "\n" not in str(e.value)
    with pytest.raises(FileNotFoundError, match="not a folder nor a local id"):
        import_minari("nobody/nothing-v0", tmp_path / "x", progress=False)
