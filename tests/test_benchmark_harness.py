"""The benchmark's trainer and evaluator (scripts/benchmarking) do what lerobot-train and lerobot-eval do.

The benchmark's figures are only as good as this: its cached samples must be exactly what
`LeRobotDataset.__getitem__` yields, its checkpoint must be a lerobot-train checkpoint, and its route
classifier must call left left.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

from benchmarking import peers  # noqa: E402
from benchmarking.evaluate import load_policy, ring_routes  # noqa: E402
from benchmarking.train import materialise, parse_train_config, train  # noqa: E402


def _config(tmp_path: Path, root: Path, repo_id: str = "local/toy") -> Path:
    cfg = {
        "dataset": {"repo_id": repo_id, "root": str(root)},
        "policy": {"type": "ddpm_head", "device": "cpu", "push_to_hub": False},
        "batch_size": 8,
        "num_workers": 0,
        "seed": 3,
        "wandb": {"enable": False},
    }
    path = tmp_path / "toy.json"
    path.write_text(json.dumps(cfg))
    return path


@pytest.mark.parametrize(
    "policy_flags", [[], ["--policy.type=act", "--policy.chunk_size=8", "--policy.n_action_steps=8"]]
)
def test_cached_samples_are_exactly_what_the_dataset_yields(toy_dataset, tmp_path, policy_flags):
    from lerobot.datasets.factory import make_dataset

    _, root = toy_dataset
    cfg = parse_train_config(_config(tmp_path, root), [*policy_flags, f"--output_dir={tmp_path / 'o'}"])
    dataset = make_dataset(cfg)
    samples = materialise(dataset, tmp_path / "cache", check=0)
    assert len(samples) == len(dataset)
    _assert_every_sample_is_the_datasets(samples, dataset)
    assert samples.tensors["action_is_pad"].any(), "the toy episodes end inside a chunk: some actions must be padding"
    # the second call reads the cache file, and gets the same tensors
    again = materialise(dataset, tmp_path / "cache")
    everything = torch.arange(len(dataset))
    assert all(torch.equal(again[everything][k], v) for k, v in samples[everything].items())


def _assert_every_sample_is_the_datasets(samples, dataset) -> None:
    batch = samples[torch.arange(len(dataset))]
    for i in range(len(dataset)):  # every frame, episode edges (padding) included
        item = dataset[i]
        for k, v in batch.items():
            assert torch.equal(v[i], item[k]), (i, k)


@pytest.fixture(scope="module", params=["video", "png"])
def two_camera_dataset(tmp_path_factory, request):
    """FetchReach seen by two 32x32 cameras, AV1 video or PNG images, 2 episodes of 12 frames: (repo_id, root)."""
    from lerobot_ddpm_head.recording.recorder import record_dataset

    root = tmp_path_factory.mktemp("cams") / "reach"
    record_dataset(
        "FetchReach-v4",
        n_episodes=2,
        root=root,
        repo_id="t/reach_cams",
        obs_type="pixels_agent_pos",
        cameras=("front", "side"),
        observation_height=32,
        observation_width=32,
        episode_length=12,
        use_videos=request.param == "video",
        progress=False,
    )
    return "t/reach_cams", root


def _camera_config(tmp_path: Path, two_camera_dataset) -> Path:
    repo_id, root = two_camera_dataset
    config = _config(tmp_path, root, repo_id)
    cfg = json.loads(config.read_text())
    cfg["policy"] |= {
        "mlp_hidden_dim": 64,
        "fast_cnn_channels": [8, 8, 16, 16],
        "spatial_softmax_num_keypoints": 8,
        "random_shift_pad": 2,
    }  # the shift (off by default) draws from the training RNG: include it
    config.write_text(json.dumps(cfg))
    return config


def test_cached_camera_samples_are_the_frames_dataset_i_gives(two_camera_dataset, tmp_path):
    from lerobot.datasets.factory import make_dataset

    cfg = parse_train_config(_camera_config(tmp_path, two_camera_dataset), [f"--output_dir={tmp_path / 'o'}"])
    dataset = make_dataset(cfg)
    assert dataset.meta.camera_keys == ["observation.images.front", "observation.images.side"]
    samples = materialise(dataset, tmp_path / "cache", check=0)
    # held once per frame, not once per window
    assert samples.frames["observation.images.side"].shape == (dataset.num_frames, 3, 32, 32)
    _assert_every_sample_is_the_datasets(samples, dataset)
    batch = samples[torch.tensor([0, 12])]  # each episode's first frame: its previous frame is padding
    assert batch["observation.images.front"].shape == (2, 2, 3, 32, 32)
    assert batch["observation.images.front_is_pad"][:, 0].all()
    assert not torch.equal(batch["observation.images.front"][0], batch["observation.images.front"][1])


def test_the_benchmark_trainer_leaves_a_lerobot_train_checkpoint(toy_dataset, tmp_path):
    _, root = toy_dataset
    out = tmp_path / "run"
    info = train(
        {
            "config_path": str(_config(tmp_path, root)),
            "flags": ["--steps=4", "--save_freq=4", "--policy.mlp_hidden_dim=64"],
            "output_dir": str(out),
            "cache_dir": str(tmp_path / "cache"),
        }
    )
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    for name in ("config.json", "model.safetensors", "train_config.json", "policy_preprocessor.json"):
        assert (ckpt / name).is_file(), name
    assert json.loads((out / "train.json").read_text()) == info
    policy, pre, post = load_policy(ckpt, {"num_inference_steps": 3})
    assert policy.config.num_inference_steps == 3 and policy.config.mlp_hidden_dim == 64
    # lerobot-train's count: the learnable parameters (the EMA twin and, without condition dropout, the null
    # condition are frozen)
    assert info["params"] == sum(p.numel() for p in policy.parameters() if p.requires_grad)
    assert info["steps"] == 4 and info["seed"] == 3 and info["samples_per_s"] > 0


def _weights(run: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(run / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")


@pytest.mark.slow
@pytest.mark.parametrize(
    "policy_flags",
    [
        ["--policy.mlp_hidden_dim=64"],
        # ACT's dropout draws from the global RNG while it trains: the epoch-start draws must match too
        ["--policy.type=act", "--policy.chunk_size=8", "--policy.n_action_steps=8", "--policy.dim_model=32",
         "--policy.n_heads=2", "--policy.dim_feedforward=64", "--policy.pretrained_backbone_weights=null"],
    ],
    ids=["ddpm_head", "act"],
)  # fmt: skip
def test_the_benchmark_trainer_trains_the_weights_lerobot_train_trains(toy_dataset, tmp_path, policy_flags):
    """Same config, flags and seed: the harness and the real lerobot-train end at the same weights.

    20 steps of batch 8 on 120 frames cross an epoch boundary, and the harness builds its sample cache in
    the run: neither may move the global RNG differently from lerobot-train.
    """
    _, root = toy_dataset
    config = _config(tmp_path, root)
    flags = [*policy_flags, "--steps=20", "--save_freq=20"]
    for seed, name in ((3, "harness"), (4, "harness-other-seed")):
        train(
            {
                "config_path": str(config),
                "flags": [*flags, f"--seed={seed}"],
                "output_dir": str(tmp_path / name),
                "cache_dir": str(tmp_path / f"cache-{name}"),
            }
        )
    cli = [str(Path(sys.executable).parent / "lerobot-train"), f"--config_path={config}", *flags, "--seed=3"]
    # one thread, as the harness trains: a 2-thread matmul sums in another order and ACT drifts by ~1e-4
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [*cli, f"--output_dir={tmp_path / 'cli'}"], capture_output=True, text=True, timeout=600, env=env
    )
    assert out.returncode == 0, out.stderr[-3000:]
    harness, cli_weights, other = (_weights(tmp_path / n) for n in ("harness", "cli", "harness-other-seed"))
    assert harness.keys() == cli_weights.keys()
    for k in harness:
        torch.testing.assert_close(harness[k], cli_weights[k], rtol=0, atol=1e-5, msg=k)
    assert any((harness[k] - other[k]).abs().max() > 1e-3 for k in harness), "another seed must train other weights"


@pytest.mark.slow
def test_the_benchmark_trainer_trains_lerobot_trains_weights_from_two_cameras(two_camera_dataset, tmp_path):
    """A camera dataset: the harness's decoded frames and lerobot-train's video reads give the same weights
    (the random shift, drawn from the global RNG while training, included)."""
    config = _camera_config(tmp_path, two_camera_dataset)
    flags = ["--steps=6", "--save_freq=6", "--seed=3"]
    train(
        {
            "config_path": str(config),
            "flags": flags,
            "output_dir": str(tmp_path / "harness"),
            "cache_dir": str(tmp_path / "c"),
        }
    )
    cli = [str(Path(sys.executable).parent / "lerobot-train"), f"--config_path={config}", *flags]
    out = subprocess.run(
        [*cli, f"--output_dir={tmp_path / 'cli'}"],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    harness, cli_weights = _weights(tmp_path / "harness"), _weights(tmp_path / "cli")
    assert any("rgb_encoder" in k or "encoder" in k for k in harness), list(harness)[:10]
    for k in harness:
        torch.testing.assert_close(harness[k], cli_weights[k], rtol=0, atol=1e-5, msg=k)


def test_ring_routes_reads_the_side_of_the_pillar():
    # three episodes: passes at x = -1 (left), at x = +1 (right), never reaches the pillar's row (|y| >= 0.5)
    xs = [
        torch.tensor([[-1.0, y, 0, 0] for y in (-2, -0.3, 0.2, 2)]),
        torch.tensor([[1.0, y, 0, 0] for y in (-2, 0.0, 2)]),
        torch.tensor([[0.0, y, 0, 0] for y in (-2, -1)]),
    ]
    episodes = {
        "observation.state": torch.cat(xs),
        "episode_index": torch.cat([torch.full((len(x),), i) for i, x in enumerate(xs)]),
    }
    assert ring_routes(episodes, 3) == ["left", "right", "none"]


def test_wilson_interval_matches_the_textbook_values_and_never_collapses():
    from benchmarking.report import wilson_interval

    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    lo, hi = wilson_interval(100, 100)  # all successes: a real lower bound, not [1, 1]
    assert lo == pytest.approx(0.9630, abs=1e-4) and hi == pytest.approx(1.0)
    assert wilson_interval(0, 100) == pytest.approx((0.0, 1 - 0.9630), abs=1e-4)
    lo3, hi3 = wilson_interval(291, 300)  # three seeds pooled: narrower than one seed's 97/100
    lo1, hi1 = wilson_interval(97, 100)
    assert lo1 < lo3 < 0.97 < hi3 < hi1
    with pytest.raises(ValueError, match="at least one episode"):
        wilson_interval(0, 0)


def test_every_peer_parses_on_every_benchmark_task(tmp_path):
    for task in peers.TASKS + peers.PIXEL_TASKS:
        for name in peers.PEERS:
            cfg = parse_train_config(
                peers.task_config(task), [*peers.flags(name, task, 10, 1), f"--output_dir={tmp_path / name}"]
            )
            assert cfg.steps == 10 and cfg.seed == 1
            assert cfg.policy.type == ("ddpm_head" if name.startswith("ddpm_head") else name.split("_")[0])
            # every peer executes as many actions per chunk as the task's ready config
            expected = json.loads(peers.task_config(task).read_text())["policy"].get("n_action_steps", 8)
            assert cfg.policy.n_action_steps == expected


@pytest.mark.slow
def test_two_harness_evaluations_of_one_checkpoint_give_the_same_episodes(tmp_path):
    from benchmarking.evaluate import run_evaluation

    from lerobot_ddpm_head.recording.recorder import record_dataset

    root = tmp_path / "ring"
    record_dataset("PointMaze_Ring-v3", n_episodes=2, root=root, repo_id="local/ring", progress=False)
    cfg = {
        "dataset": {"repo_id": "local/ring", "root": str(root)},
        "policy": {"type": "ddpm_head", "device": "cpu", "push_to_hub": False, "mlp_hidden_dim": 32},
        "batch_size": 8,
        "num_workers": 0,
        "seed": 1,
        "wandb": {"enable": False},
    }
    (tmp_path / "ring.json").write_text(json.dumps(cfg))
    train(
        {
            "config_path": str(tmp_path / "ring.json"),
            "flags": ["--steps=2", "--save_freq=2"],
            "output_dir": str(tmp_path / "run"),
            "cache_dir": str(tmp_path / "cache"),
        }
    )
    spec = {
        "checkpoint": str(tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"),
        "task": "PointMaze_Ring-v3",
        "episodes": 2,
        "batch_size": 2,
        "episode_length": 20,
        "return_episode_data": True,
    }

    calls = iter(range(100))

    def actions(start_seed: int) -> torch.Tensor:
        torch.manual_seed(next(calls))  # whatever the global RNG held before must not matter
        result, info = run_evaluation({**spec, "start_seed": start_seed})
        assert result["start_seed"] == start_seed and len(result["per_episode_success"]) == 2
        return info["episodes"]["action"]

    first = actions(1000)
    assert torch.equal(first, actions(1000))  # same seed: the same episodes, action for action
    assert not torch.equal(first, actions(1001))  # another seed: other noise, other actions


def test_ring_chunk_table_calls_left_right_and_between_by_the_summed_x_action():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "ring_chunks", Path(__file__).resolve().parent.parent / "scripts" / "ring_chunks.py"
    )
    ring_chunks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ring_chunks)
    step = np.zeros((4, 8, 2))
    step[0, :, 0], step[1, :, 0], step[2, :, 0], step[3, :, 0] = -1.0, -0.5, 0.1, 1.0  # Σx = -8, -4, 0.8, 8
    table = ring_chunks.route_table(step)
    assert (table["left"], table["right"], table["between"]) == (0.5, 0.25, 0.25)
    assert table["chunks"] == 4 and table["std_sum_x"] > 5
