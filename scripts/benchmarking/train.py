"""lerobot-train's update, with the dataset's samples read once instead of once per step.

On this project's 2-core CPU, `lerobot-train` spends most of its time in `LeRobotDataset.__getitem__`:
4–5 ms a sample on a state-only dataset (~5 steps/s at batch 64 whatever the policy), and on a camera
dataset the AV1 video decoding of every frame of every window again (3.7 ms a sample of two 64x64 frames,
~10 ms of two 96x96 ones). That makes a benchmark over tasks × policies × seeds unaffordable and hides the
policies' own cost. This trainer builds everything exactly as `lerobot-train` does — `TrainPipelineConfig`
parsed by draccus from the same config file and flags, `make_dataset` (with each policy's
`delta_timestamps`), `make_policy`, `make_pre_post_processors` with the dataset's statistics,
`make_optimizer_and_scheduler`, the `EpisodeAwareSampler` with the policy's `drop_n_last_frames`, an
`Accelerator`, LeRobot's own `update_policy` and `save_checkpoint` — and differs in one thing: every
sample the sampler can yield is materialised once (cached on disk per dataset and `delta_timestamps`;
video cameras as their decoded uint8 frames and each sample's window of frame indices), and each batch is
gathered from those tensors in the sampler's order. The checkpoint it writes is a `lerobot-train`
checkpoint (`checkpoints/last/pretrained_model`), loadable by `lerobot-eval`.

Run as a subprocess per training (`python -m benchmarking.train SPEC.json` from scripts/) so its peak
memory is its own.
"""

from __future__ import annotations

import hashlib
import json
import resource
import sys
import time
from pathlib import Path

import torch


def parse_train_config(config_path: Path, flags: list[str]):
    """The TrainPipelineConfig `lerobot-train --config_path=... <flags>` would build, validated."""
    import draccus
    import lerobot.policies  # noqa: F401  (registers LeRobot's --policy.type choices, as lerobot-train does)
    from lerobot.configs.train import TrainPipelineConfig

    import lerobot_ddpm_head  # noqa: F401  (registers --policy.type=ddpm_head and our env types)

    cfg = draccus.parse(config_class=TrainPipelineConfig, config_path=str(config_path), args=flags)
    cfg.validate()
    return cfg


class Samples:
    """Every training sample the sampler can yield, held once: ``samples[idx]`` is the batch of `idx`.

    `tensors`: {key: (num_frames, ...)} — states, action chunks, `*_is_pad` flags, indices. A camera is held
    as its frames rather than one window per sample (a 2-frame window repeats every frame twice):
    `frames[cam]` (num_frames, C, H, W) uint8 and `windows[cam]` (num_frames, T) the frame indices of each
    sample's window (LeRobot's clamped indices). A video camera's windows come out uint8, as
    `make_dataset`'s datasets yield them (the training loop turns them into floats as lerobot-train's
    does); an image (PNG) camera's as the floats `dataset[i]` gives, through `levels[cam]` (256,), the float
    of each uint8 level in LeRobot's image transform.
    """

    def __init__(self, tensors: dict, frames: dict, windows: dict, levels: dict | None = None):
        self.tensors, self.frames, self.windows, self.levels = tensors, frames, windows, levels or {}

    def __len__(self) -> int:
        return len(next(iter(self.tensors.values())))

    def __getitem__(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        batch = {k: v[idx] for k, v in self.tensors.items()}
        for cam, frames in self.frames.items():
            window = frames[self.windows[cam][idx]]  # (B, [T,] C, H, W) uint8
            batch[cam] = self.levels[cam][window.long()] if cam in self.levels else window
        return batch

    def state(self) -> dict:
        return {"tensors": self.tensors, "frames": self.frames, "windows": self.windows, "levels": self.levels}


def _decode_videos(dataset, reader, columns: dict) -> dict[str, torch.Tensor]:
    """{cam: (num_frames, C, H, W)}: every frame of every video camera, decoded once per episode by
    LeRobot's own reader (`_query_videos`, in the dtype `dataset[i]` gives: uint8 from `make_dataset`)."""
    cams = dataset.meta.video_keys
    ep_index, timestamps = columns["episode_index"], columns["timestamp"]
    decoded = {cam: [] for cam in cams}
    for ep in torch.unique_consecutive(ep_index).tolist():
        ts = timestamps[ep_index == ep].tolist()
        for cam, x in reader._query_videos({cam: ts for cam in cams}, ep).items():  # (T, C, H, W)
            decoded[cam].append(x.reshape(len(ts), *x.shape[-3:]))
    return {cam: torch.cat(decoded[cam]) for cam in cams}


def _read_images(hf, cams: list[str], chunk: int = 1000) -> tuple[dict, dict]:
    """Every frame of every image (PNG) camera as uint8, with the level table back to LeRobot's floats.

    Returns ({cam: (num_frames, C, H, W) uint8}, {cam: (256,) float32}); refuses frames that are not
    `level / 255` floats (the table would not give `dataset[i]` back).
    """
    frames, levels = {}, {}
    for cam in cams:
        parts, table, seen = [], torch.zeros(256), torch.zeros(256, dtype=torch.bool)
        for start in range(0, len(hf), chunk):
            x = torch.stack(hf[start : start + chunk][cam])  # (n, C, H, W) float in [0, 1]
            u8 = (x * 255).round().to(torch.uint8)
            table[u8.flatten().long()] = x.flatten()
            seen[u8.flatten().long()] = True
            if not torch.equal(table[u8.long()], x):
                raise RuntimeError(f"{cam}: the frames are not uint8 levels / 255; use lerobot-train")
            parts.append(u8)
        table[~seen] = torch.arange(256, dtype=table.dtype)[~seen] / 255  # levels no frame has: never read
        frames[cam], levels[cam] = torch.cat(parts), table
    return frames, levels


def materialise(dataset, cache_dir: Path, check: int = 32) -> Samples:
    """Every frame's training sample (:class:`Samples`), cached on disk per dataset and `delta_timestamps`.

    Uses LeRobot's own window logic (the dataset reader's `_get_query_indices`: clamped indices and
    `*_is_pad` flags per `delta_timestamps`) and gathers from the columns read once, instead of
    `dataset[i]`, whose per-key column reads make it O(num_frames) per sample (16 ms a sample at 8k
    frames here); video cameras are decoded once per episode by the reader's `_query_videos` (`dataset[i]`
    decodes every frame of a window again: ~10 ms a sample of two 96x96 frames here). `check` random
    samples are compared with `dataset[i]`, so a LeRobot change that made the two differ fails loudly here
    rather than silently training on other data.
    """
    # "frames": the cache layout with camera frames (a cache of the earlier tensors-only layout is not reused)
    key = json.dumps(["frames", str(dataset.root), dataset.delta_timestamps, dataset.num_frames], sort_keys=True)
    path = cache_dir / f"samples-{hashlib.sha1(key.encode()).hexdigest()[:16]}.pt"
    if path.is_file():
        return Samples(**torch.load(path))
    if dataset.meta.depth_keys:
        raise ValueError("the benchmark trainer caches RGB cameras; this dataset has depth maps: use lerobot-train")
    if dataset.image_transforms is not None:
        raise ValueError("the benchmark trainer cannot cache samples with image_transforms on: use lerobot-train")
    dataset[0]  # loads the reader
    reader = dataset._ensure_reader()
    hf = dataset.hf_dataset
    videos, images = (
        list(dataset.meta.video_keys),
        [k for k in dataset.meta.camera_keys if k not in dataset.meta.video_keys],
    )
    cams = videos + images
    columns = {
        k: torch.stack(list(hf[k])) if isinstance(hf[k][0], torch.Tensor) else torch.as_tensor(hf[k])
        for k in hf.column_names
        if k not in cams
    }
    abs_index, ep_index = columns["index"].tolist(), columns["episode_index"].tolist()
    windows = {k: [] for k in (reader.delta_indices or {})}
    pads = {k: [] for k in windows}
    for abs_idx, ep_idx in zip(abs_index, ep_index, strict=True):
        if not windows:
            break
        query, padding = reader._get_query_indices(abs_idx, ep_idx)
        for k in windows:
            windows[k].append(query[k])
            pads[k].append(padding[f"{k}_is_pad"])
    first = abs_index[0]  # hf rows are absolute indices offset by the first one (a full dataset: 0)
    tensors = {k: v for k, v in columns.items() if k not in windows}
    frame_windows = {}
    for k in windows:
        rows = torch.as_tensor(windows[k]) - first  # (num_frames, T)
        if k in cams:
            frame_windows[k] = rows
        else:
            tensors[k] = columns[k][rows]
        tensors[f"{k}_is_pad"] = torch.stack(pads[k])
    frames = _decode_videos(dataset, reader, columns) if videos else {}
    image_frames, levels = _read_images(hf, images) if images else ({}, {})
    frames |= image_frames
    for cam in cams:  # a camera without delta_timestamps: each sample is its own frame
        frame_windows.setdefault(cam, torch.arange(len(abs_index)))
    samples = Samples(tensors, frames, frame_windows, levels)
    # the check draws from its own generator: the global RNG must reach make_policy as lerobot-train leaves
    # it, whether or not the cache existed (same seed, same initial weights)
    for i in torch.randint(len(dataset), (check,), generator=torch.Generator().manual_seed(0)).tolist():
        item, cached = dataset[i], samples[torch.tensor([i])]
        for k, v in cached.items():
            if k in item and not torch.equal(v[0], item[k]):
                raise RuntimeError(f"cached sample {i} differs from dataset[{i}] in {k!r}; use lerobot-train")
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(samples.state(), tmp)
    tmp.rename(path)  # atomic: a concurrent or interrupted run never reads half a file
    return samples


def batches(sampler, batch_size: int):
    """Index batches in the sampler's order, epoch after epoch (DataLoader with drop_last=False).

    Each epoch starts as a DataLoader's iterator does: it draws its workers' base seed, one int64, from
    the global torch RNG. Policies whose training draws from that RNG (LeRobot diffusion's noise, ACT's
    dropout) then see the same numbers as under lerobot-train.
    """
    while True:
        torch.empty((), dtype=torch.int64).random_()
        idx = list(sampler)
        for i in range(0, len(idx), batch_size):
            yield torch.as_tensor(idx[i : i + batch_size])


def train(spec: dict) -> dict:
    """Train one policy; returns timings, memory and parameter count (also written to <out>/train.json)."""
    from accelerate import Accelerator
    from lerobot.common.train_utils import get_step_checkpoint_dir, save_checkpoint, update_last_checkpoint
    from lerobot.datasets import EpisodeAwareSampler
    from lerobot.datasets.factory import make_dataset
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_train import update_policy
    from lerobot.utils.logging_utils import AverageMeter, MetricsTracker
    from lerobot.utils.random_utils import set_seed

    out = Path(spec["output_dir"])
    cfg = parse_train_config(Path(spec["config_path"]), [*spec["flags"], f"--output_dir={out}"])
    torch.set_num_threads(1)
    set_seed(cfg.seed)
    dataset = make_dataset(cfg)
    t0 = time.perf_counter()
    samples = materialise(dataset, Path(spec["cache_dir"]))
    materialise_s = time.perf_counter() - t0

    policy = make_policy(cfg=cfg.policy, ds_meta=dataset.meta)
    pre, post = make_pre_post_processors(policy_cfg=cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, lr_scheduler = make_optimizer_and_scheduler(cfg, policy)
    accelerator = Accelerator(step_scheduler_with_optimizer=False, cpu=cfg.policy.device == "cpu")
    policy, optimizer, lr_scheduler = accelerator.prepare(policy, optimizer, lr_scheduler)
    sampler = EpisodeAwareSampler(
        dataset.meta.episodes["dataset_from_index"],
        dataset.meta.episodes["dataset_to_index"],
        episode_indices_to_use=dataset.episodes,
        drop_n_last_frames=getattr(cfg.policy, "drop_n_last_frames", 0),
        shuffle=True,
        seed=cfg.seed if cfg.seed is not None else 0,
    )
    metrics = {k: AverageMeter(k, ":.3f") for k in ("loss", "grad_norm", "lr", "update_s")}
    tracker = MetricsTracker(cfg.batch_size, dataset.num_frames, dataset.num_episodes, metrics)
    losses = []
    policy.train()
    t0 = time.perf_counter()
    for step, idx in zip(range(cfg.steps), batches(sampler, cfg.batch_size), strict=False):
        batch = samples[idx]
        for cam in samples.frames:  # as lerobot-train's loop does (video frames come as uint8)
            if batch[cam].dtype == torch.uint8:
                batch[cam] = batch[cam].to(dtype=torch.float32) / 255.0
        batch = pre(batch)
        tracker, _ = update_policy(
            tracker, policy, batch, optimizer, cfg.optimizer.grad_clip_norm, accelerator, lr_scheduler
        )
        losses.append(tracker.loss.val)
        if step % 500 == 0:
            print(f"step {step} loss {tracker.loss.val:.4f} {time.perf_counter() - t0:.0f}s", flush=True)
    train_s = time.perf_counter() - t0

    ckpt = get_step_checkpoint_dir(cfg.output_dir, cfg.steps, cfg.steps)
    save_checkpoint(ckpt, cfg.steps, cfg, accelerator.unwrap_model(policy), optimizer, lr_scheduler, pre, post)
    update_last_checkpoint(ckpt)
    trainable = accelerator.unwrap_model(policy)
    info = {
        "steps": cfg.steps,
        "batch_size": cfg.batch_size,
        "seed": cfg.seed,
        "train_s": round(train_s, 2),
        "materialise_s": round(materialise_s, 2),
        "samples_per_s": round(cfg.steps * cfg.batch_size / train_s, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        # lerobot-train's num_learnable_params: ddpm_head's EMA twin has requires_grad off, not counted
        "params": sum(p.numel() for p in trainable.parameters() if p.requires_grad),
        "final_loss_mean_last_100": round(sum(losses[-100:]) / len(losses[-100:]), 5),
    }
    (out / "train.json").write_text(json.dumps(info, indent=2))
    return info


if __name__ == "__main__":
    print(json.dumps(train(json.loads(Path(sys.argv[1]).read_text()))))
