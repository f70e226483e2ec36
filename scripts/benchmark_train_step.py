"""Where a training step's time goes on a camera dataset: data loading, augmentation, image encoder, head.

For one ready pixel config (`configs/<task>-pixels.json`, its dataset recorded) and each image trunk asked
for, builds the policy as `lerobot-train` does (`benchmarking.train`'s parsing, `make_dataset`,
`make_policy`, processors, optimizer, LeRobot's `update_policy`) and times, per batch, median of --reps
after --warmup, all in this one process on one thread:

* ``load_dataset``: the batch as lerobot-train's loader assembles it, `dataset[i]` for each sample (AV1
  decoding, or PNG decoding, of every frame of every window by LeRobot's reader) plus the collate;
* ``load_cached``: the same batch gathered from the frames decoded once (`benchmarking.train.Samples`,
  the benchmark harness's cache), uint8 -> float as lerobot-train's loop does;
* ``preprocess``: LeRobot's normaliser pipeline;
* ``augment``: the random shift alone, on the step's B·S·cameras images;
* ``encoder``: the image encoder's forward and backward on those images (shift included);
* ``update``: LeRobot's `update_policy` (forward, backward, clip, optimizer step, EMA);
* ``head``: update − encoder (the denoiser at K noise draws, the loss, the optimizer and EMA).

    python scripts/benchmark_train_step.py --task PointMaze_Medium-v3-pixels
    python scripts/benchmark_train_step.py --task PointMaze_Medium-v3-pixels --dataset-root data/medium_av1 --out ...

Writes benchmarks/train_step_<task>.json. Run with OMP_NUM_THREADS=1.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark_latency import median_ms  # noqa: E402
from benchmarking.peers import ROOT, task_config  # noqa: E402
from benchmarking.train import materialise, parse_train_config  # noqa: E402


def breakdown(task: str, backbone: str, reps: int, warmup: int, cache_dir: Path, root: Path | None = None) -> dict:
    from accelerate import Accelerator
    from lerobot.datasets.factory import make_dataset
    from lerobot.optim.factory import make_optimizer_and_scheduler
    from lerobot.policies import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_train import update_policy
    from lerobot.utils.logging_utils import AverageMeter, MetricsTracker
    from torch.utils.data import default_collate

    from lerobot_ddpm_head.vision import random_shift

    cfg = parse_train_config(
        task_config(task),
        [f"--policy.vision_backbone={backbone}", f"--output_dir={ROOT / 'outputs' / 'train_step'}"],
    )
    data = root or ROOT / cfg.dataset.root
    if not (data / "meta" / "info.json").is_file():
        raise SystemExit(f"{task}: no dataset at {data}; record it first (bash scripts/main.sh --task {task})")
    cfg.dataset.root = str(data)
    dataset = make_dataset(cfg)
    samples = materialise(dataset, cache_dir)
    policy = make_policy(cfg=cfg.policy, ds_meta=dataset.meta)
    pre, _ = make_pre_post_processors(policy_cfg=cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, lr_scheduler = make_optimizer_and_scheduler(cfg, policy)
    accelerator = Accelerator(step_scheduler_with_optimizer=False, cpu=True)
    policy, optimizer, lr_scheduler = accelerator.prepare(policy, optimizer, lr_scheduler)
    policy.train()
    cams = list(dataset.meta.camera_keys)
    generator = torch.Generator().manual_seed(0)
    idx = torch.randint(len(dataset), (cfg.batch_size,), generator=generator)

    def to_float(batch: dict) -> dict:
        for cam in cams:  # video frames come as uint8, PNG images as floats already
            if batch[cam].dtype == torch.uint8:
                batch[cam] = batch[cam].to(dtype=torch.float32) / 255.0
        return batch

    def load_dataset() -> dict:
        items = [dataset[i] for i in idx.tolist()]
        return to_float(default_collate([{k: v for k, v in it.items() if isinstance(v, torch.Tensor)} for it in items]))

    def load_cached() -> dict:
        return to_float(samples[idx])

    raw = load_cached()
    batch = pre(dict(raw))
    images = torch.stack([batch[c] for c in cams], dim=2).flatten(0, 2)  # (B · S · cameras, C, H, W)
    encoder = accelerator.unwrap_model(policy).model.encoder
    pad = cfg.policy.random_shift_pad

    def encode() -> None:
        feats = encoder.encode_images({c: batch[c] for c in cams})
        feats.sum().backward()

    tracker = MetricsTracker(
        cfg.batch_size,
        dataset.num_frames,
        dataset.num_episodes,
        {k: AverageMeter(k, ":.3f") for k in ("loss", "grad_norm", "lr", "update_s")},
    )

    def update() -> None:
        update_policy(tracker, policy, batch, optimizer, cfg.optimizer.grad_clip_norm, accelerator, lr_scheduler)

    row = {
        "task": task,
        "dataset": str(data),
        "frames_stored_as": "video" if dataset.meta.video_keys else "images",
        "backbone": backbone,
        "batch_size": cfg.batch_size,
        "images_per_step": int(images.shape[0]),
        "image_shape": list(images.shape[1:]),
        "noise_draws_per_sample": cfg.policy.noise_samples_per_item,
        "encoder_params": sum(p.numel() for p in encoder.rgb_encoders.parameters()),
        "load_dataset_ms": median_ms(load_dataset, max(3, reps // 4), 1),
        "load_cached_ms": median_ms(load_cached, reps, warmup),
        "preprocess_ms": median_ms(lambda: pre(dict(raw)), reps, warmup),
        "augment_ms": median_ms(lambda: random_shift(images, pad, generator), reps, warmup) if pad else 0.0,
        "encoder_ms": median_ms(encode, reps, warmup),
        "update_ms": median_ms(update, reps, warmup),
    }
    row["head_ms"] = row["update_ms"] - row["encoder_ms"]
    row["steps_per_s_lerobot_train_one_core"] = 1000 / (
        row["load_dataset_ms"] + row["preprocess_ms"] + row["update_ms"]
    )
    row["steps_per_s_cached"] = 1000 / (row["load_cached_ms"] + row["preprocess_ms"] + row["update_ms"])
    return {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    pixel_configs = sorted(c.stem for c in (ROOT / "configs").glob("*-pixels.json"))
    p.add_argument("--task", default="PointMaze_Medium-v3-pixels", choices=pixel_configs)
    p.add_argument("--backbones", nargs="+", default=["fast_cnn", "resnet18"])
    p.add_argument("--dataset-root", type=Path, help="another recording of the task (default: the config's)")
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for backbone in args.backbones:
        row = breakdown(
            args.task, backbone, args.reps, args.warmup, ROOT / "outputs" / "benchmark" / "cache", args.dataset_root
        )
        print(json.dumps(row), flush=True)
        rows.append(row)
    out = args.out or ROOT / "benchmarks" / f"train_step_{args.task}.json"
    result = {
        "command": "python scripts/benchmark_train_step.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": {"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "threads": 1},
        "rows": rows,
    }
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
