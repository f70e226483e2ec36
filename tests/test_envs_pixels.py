"""``obs_type="pixels_agent_pos"``: camera views + proprioception only, in the env, in recorded datasets and in
``lerobot-eval`` (the dataset's keys and the env's keys are the same)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

from lerobot_ddpm_head.envs.configs import config_for_task
from lerobot_ddpm_head.envs.families import FAMILIES

BIN = Path(sys.executable).parent


# ---------------------------------------------------------------- config (no MuJoCo)
@pytest.mark.parametrize(
    "task,cams,state_dim",
    [
        ("FetchReach-v4", ["front", "side"], 10),
        ("FetchPush-v4", ["front", "side"], 10),
        ("PointMaze_Ring-v3", ["top"], 4),
    ],
)
def test_config_declares_views_and_proprioception_only(task, cams, state_dim):
    cfg = config_for_task(task, obs_type="pixels_agent_pos", observation_height=64, observation_width=80)
    assert cfg.cameras == cams  # the task's default views
    assert set(cfg.features) == {"action", "agent_pos", *(f"pixels/{c}" for c in cams)}
    assert cfg.features["agent_pos"].shape == (state_dim,)
    assert all(cfg.features[f"pixels/{c}"].shape == (64, 80, 3) for c in cams)
    assert {cfg.features_map[f"pixels/{c}"] for c in cams} == {f"observation.images.{c}" for c in cams}
    feats = cfg.dataset_features()
    assert set(feats) == {"observation.state", "action", *(f"observation.images.{c}" for c in cams)}
    names = feats["observation.state"]["names"]
    assert not any("goal" in n or "object" in n for n in names), names


def test_cameras_are_selectable_and_keep_their_order():
    cfg = config_for_task("FetchPush-v4", obs_type="pixels_agent_pos", cameras=["top", "front"])
    assert [k for k in cfg.dataset_features() if k.startswith("observation.images.")] == [
        "observation.images.top",
        "observation.images.front",
    ]


def test_bad_camera_name_is_refused_in_one_line_naming_it_and_the_valid_ones():
    with pytest.raises(ValueError) as e:
        config_for_task("FetchPush-v4", obs_type="pixels_agent_pos", cameras=["front", "wrist"])
    msg = str(e.value)
    assert "\n" not in msg and "'wrist'" in msg
    assert all(name in msg for name in FAMILIES["fetch"].cameras)


@pytest.mark.parametrize(
    "kwargs,needle",
    [
        ({"task": "FetchPush-v4", "obs_type": "pixels_agent_pos", "cameras": ["side", "side"]}, "twice"),
        ({"task": "FetchPush-v4", "obs_type": "pixels_agent_pos", "cameras": []}, "empty"),
        ({"task": "FetchPush-v4", "obs_type": "state", "cameras": ["front"]}, "pixels_agent_pos"),
        ({"task": "AdroitHandDoor-v1", "obs_type": "pixels_agent_pos"}, "not offered for adroit"),
    ],
)
def test_invalid_camera_configs_are_refused(kwargs, needle):
    task = kwargs.pop("task")
    with pytest.raises(ValueError, match=needle):
        config_for_task(task, **kwargs)


def test_pixels_state_is_unchanged():
    cfg = config_for_task("FetchPush-v4", obs_type="pixels_state")
    assert cfg.cameras is None
    assert set(cfg.features) == {"action", "agent_pos", "environment_state", "pixels"}
    assert cfg.features_map["pixels"] == "observation.image"


# ---------------------------------------------------------------- the env
def _red(img):
    img = img.astype(int)
    return (img[..., 0] > 180) & (img[..., 1] < 70) & (img[..., 2] < 70)


def test_fetch_reach_two_views_show_the_goal_and_give_proprioception_only():
    env = config_for_task("FetchReach-v4", obs_type="pixels_agent_pos").make()
    try:
        obs, _ = env.reset(seed=0)
        assert set(obs) == {"agent_pos", "pixels"} and set(obs["pixels"]) == {"front", "side"}
        assert env.observation_space.contains(obs)
        raw = env.get_wrapper_attr("raw_obs")
        np.testing.assert_allclose(obs["agent_pos"], raw["observation"], rtol=1e-6)  # Reach: exactly these 10
        assert not np.array_equal(obs["pixels"]["front"], obs["pixels"]["side"])
        assert all(_red(img).sum() >= 6 for img in obs["pixels"].values())  # the target is several pixels
        obs2, *_ = env.step(np.array([1.0, 0.0, 0.0, 0.0], np.float32))
        assert not np.array_equal(obs2["pixels"]["front"], obs["pixels"]["front"])  # frames follow the arm
    finally:
        env.close()


def test_pointmaze_top_view_puts_the_goal_where_it_is():
    """The top-down view is fitted to the walls, +x right, +y up: the red goal ball projects where a pinhole
    camera at the fitted distance puts it."""
    from lerobot_ddpm_head.envs.cameras import _top_down

    env = config_for_task("PointMaze_Medium-v3", obs_type="pixels_agent_pos").make()
    try:
        obs, _ = env.reset(seed=3)
        img = obs["pixels"]["top"]
        pe = env.unwrapped.point_env
        cam = _top_down(pe.model)
        goal = env.get_wrapper_attr("state_obs")["environment_state"]
        z = pe.data.site_xpos[env.unwrapped.target_site_id][2]
        half = (cam["distance"] - z) * math.tan(math.radians(pe.model.vis.global_.fovy) / 2)
        u = (goal[0] - cam["lookat"][0]) / half * 48 + 48
        v = 48 - (goal[1] - cam["lookat"][1]) / half * 48
        rows, cols = np.nonzero(_red(img))
        assert rows.size >= 6
        assert abs(cols.mean() + 0.5 - u) < 1.5 and abs(rows.mean() + 0.5 - v) < 1.5, (cols.mean(), rows.mean(), u, v)
    finally:
        env.close()


# ---------------------------------------------------------------- recorded datasets and lerobot-eval
@pytest.fixture(scope="module")
def push_pixels(tmp_path_factory):
    from lerobot_ddpm_head.recording.recorder import record_dataset

    root = tmp_path_factory.mktemp("px") / "push"
    cfg = config_for_task("FetchPush-v4", obs_type="pixels_agent_pos", episode_length=8)
    record_dataset(cfg, n_episodes=2, root=root, repo_id="t/push_px", use_videos=False, progress=False)
    return cfg, root


def test_fetch_dataset_holds_both_views_and_no_goal(push_pixels):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    cfg, root = push_pixels
    ds = LeRobotDataset("t/push_px", root=root)
    assert ds.num_episodes == 2 and ds.num_frames == 16
    feats = ds.meta.features
    assert feats["observation.images.front"]["dtype"] == "image"
    assert {k for k in feats if k.startswith("observation.")} == {
        "observation.state",
        "observation.images.front",
        "observation.images.side",
    }
    item = ds[0]
    assert item["observation.images.front"].shape == (3, 96, 96) and item["observation.state"].shape == (10,)
    # PNG is lossless: frame 0 is the env's own reset image, so the recorder renames without touching pixels.
    env = cfg.make()
    try:
        obs, _ = env.reset(seed=0)
    finally:
        env.close()
    for cam in ("front", "side"):
        got = (item[f"observation.images.{cam}"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        np.testing.assert_array_equal(got, obs["pixels"][cam])


def test_pointmaze_video_dataset(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_ddpm_head.recording.recorder import record_dataset

    root = tmp_path / "ring"
    record_dataset(
        "PointMaze_Ring-v3",
        n_episodes=2,
        root=root,
        repo_id="t/ring_px",
        obs_type="pixels_agent_pos",
        episode_length=12,
        observation_height=64,
        observation_width=64,
        progress=False,
    )
    ds = LeRobotDataset("t/ring_px", root=root)
    assert ds.meta.features["observation.images.top"]["dtype"] == "video"
    assert "observation.environment_state" not in ds.meta.features
    assert ds.meta.features["observation.state"]["names"] == ["x", "y", "vx", "vy"]
    item = ds[ds.num_frames - 1]
    assert item["observation.images.top"].shape == (3, 64, 64)
    assert float(item["observation.images.top"].std()) > 0.05  # a picture, not a blank frame


def _first_frames(root, repo_id, key):
    """Each episode's first camera frame as stored, uint8 HWC."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    starts = [int(i) for i in ds.meta.episodes["dataset_from_index"]]
    return [(ds[i][key].permute(1, 2, 0).numpy() * 255).round().astype(np.int16) for i in starts]


def test_lossless_video_keeps_every_pixel_of_the_render_and_appending_keeps_the_codec(tmp_path):
    from lerobot_ddpm_head.recording.recorder import record_dataset

    kwargs = dict(obs_type="pixels_agent_pos", episode_length=6, observation_height=64, observation_width=64)
    root = tmp_path / "ll"
    record_dataset("PointMaze_Medium-v3", n_episodes=1, root=root, repo_id="t/ll", video_codec="lossless",
                   progress=False, **kwargs)  # fmt: skip
    record_dataset("PointMaze_Medium-v3", n_episodes=1, root=root, repo_id="t/ll", append=True, progress=False,
                   **kwargs)  # fmt: skip
    info = json.loads((root / "meta" / "info.json").read_text())["features"]["observation.images.top"]["info"]
    assert (info["video.codec"], info["video.pix_fmt"], info["video.crf"]) == ("h264", "yuv444p", 0)
    env = config_for_task("PointMaze_Medium-v3", **kwargs).make()
    try:
        renders = [env.reset(seed=s)[0]["pixels"]["top"].astype(np.int16) for s in (0, 1)]
    finally:
        env.close()
    stored = _first_frames(root, "t/ll", "observation.images.top")
    # both episodes (the appended one too): at most 2/255 from the render -- the RGB -> YUV 4:4:4 rounding
    assert max(int(np.abs(a - b).max()) for a, b in zip(stored, renders, strict=True)) <= 2
    # LeRobot's default AV1 moves the goal marker's pixels much further
    av1 = tmp_path / "av1"
    record_dataset("PointMaze_Medium-v3", n_episodes=1, root=av1, repo_id="t/av1", progress=False, **kwargs)
    assert np.abs(_first_frames(av1, "t/av1", "observation.images.top")[0] - renders[0]).max() > 20


def test_cli_refuses_a_video_codec_for_png_frames():
    from lerobot_ddpm_head.recording.cli import main

    with pytest.raises(SystemExit, match="drop --images/--no-video or --video-codec"):
        main(["--task", "PointMaze_Ring-v3", "--images", "--video-codec", "lossless"])


def test_an_unknown_video_codec_is_refused_before_anything_is_written(tmp_path):
    from lerobot_ddpm_head.recording.recorder import record_dataset

    with pytest.raises(ValueError, match="is not one of \\['av1', 'lossless'\\]: pick one"):
        record_dataset("PointMaze_Ring-v3", n_episodes=1, root=tmp_path / "x", video_codec="h265", progress=False,
                       obs_type="pixels_agent_pos")  # fmt: skip
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_lerobot_eval_runs_a_policy_built_from_the_two_camera_dataset(push_pixels, tmp_path):
    from helpers import save_tiny_act

    _, root = push_pixels
    out = save_tiny_act(root, "t/push_px", tmp_path / "policy", chunk_size=5)
    cameras = json.loads((out / "config.json").read_text())["input_features"]
    assert {k for k, f in cameras.items() if f["type"] == "VISUAL"} == {
        "observation.images.front",
        "observation.images.side",
    }
    res = subprocess.run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={out}",
            "--env.type=fetch",
            "--env.task=FetchPush-v4",
            "--env.obs_type=pixels_agent_pos",
            "--env.cameras=[front,side]",
            "--env.episode_length=6",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert "pc_success" in json.dumps(info)


# ---------------------------------------------------------------- the CLI
def test_cli_refuses_a_bad_camera_in_one_line(capsys):
    from lerobot_ddpm_head.recording.cli import main

    rc = main(["--task", "FetchPush-v4", "--obs-type", "pixels_agent_pos", "--cameras", "front,wrist", "--root", "x"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "'wrist'" in err and "front, side" in err.replace("wide, ", "")


def test_cli_refuses_camera_with_another_obs_type():
    from lerobot_ddpm_head.recording.cli import main

    with pytest.raises(SystemExit, match="--camera means --obs-type pixels_state"):
        main(["--task", "FetchPush-v4", "--camera", "--obs-type", "pixels_agent_pos"])
