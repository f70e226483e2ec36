"""Soak: many `select_action` calls in a row (LeRobot's evaluation loop) with flat memory and a steady rate.

    .venv/bin/python scripts/soak.py [--calls 2000] [--minutes 2] [--checkpoint DIR] [--out benchmarks/soak.json]

Part 1 calls `select_action` --calls times on one policy (reset every 50 calls, like episodes) and samples the
process RSS every 100 calls; part 2 runs the same loop for --minutes and records calls/s per 10-s window.
Without --checkpoint it uses an untrained default-size ddpm_head (state 4, env 2, action 2; MLP, DDIM-10).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch


def rss_mib() -> float:
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def make_policy(checkpoint: str | None):
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_ddpm_head import DdpmHeadConfig
    from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

    if checkpoint:
        return DdpmHeadPolicy.from_pretrained(checkpoint).eval()
    cfg = DdpmHeadConfig(
        device="cpu",
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (2,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
    )
    return DdpmHeadPolicy(cfg).eval()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--minutes", type=float, default=2.0)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="benchmarks/soak.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    policy = make_policy(args.checkpoint)
    keys = {k: ft.shape for k, ft in policy.config.input_features.items()}
    obs = lambda: {k: torch.randn(1, *shape) for k, shape in keys.items()}  # noqa: E731

    rss = [(0, rss_mib())]
    t0 = time.perf_counter()
    for i in range(1, args.calls + 1):
        if i % 50 == 0:
            policy.reset()
        action = policy.select_action(obs())
        assert bool(torch.isfinite(action).all())
        if i % 100 == 0:
            rss.append((i, rss_mib()))
    part1_s = time.perf_counter() - t0
    print(
        f"{args.calls} select_action calls in {part1_s:.1f} s ({args.calls / part1_s:.0f}/s); "
        f"RSS {rss[0][1]:.1f} -> {rss[1][1]:.1f} (after 100) -> {rss[-1][1]:.1f} MiB (after {args.calls})"
    )

    windows, calls, t_start = [], 0, time.perf_counter()
    w_start, w_calls = t_start, 0
    while time.perf_counter() - t_start < 60 * args.minutes:
        if calls % 50 == 0:
            policy.reset()
        policy.select_action(obs())
        calls += 1
        w_calls += 1
        now = time.perf_counter()
        if now - w_start >= 10:
            windows.append(w_calls / (now - w_start))
            w_start, w_calls = now, 0
    rss_end = rss_mib()
    if windows:
        print(
            f"{args.minutes} min loop: {calls} calls; calls/s per 10-s window first {windows[0]:.0f}, last "
            f"{windows[-1]:.0f}, min {min(windows):.0f}, max {max(windows):.0f}; RSS at end {rss_end:.1f} MiB"
        )
    result = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "torch_threads": args.threads,
        "cpu_count": os.cpu_count(),
        "checkpoint": args.checkpoint,
        "calls": args.calls,
        "part1_seconds": part1_s,
        "rss_mib_by_call": rss,
        "minutes": args.minutes,
        "loop_calls": calls,
        "loop_rate_per_10s_window": windows,
        "rss_mib_end": rss_end,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
