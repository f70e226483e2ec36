"""Two-route fidelity on the ring maze: ddpm_head against LeRobot's `diffusion` and `act`, same data, same budget.

For each policy: `lerobot-train` on the same recorded dataset with the same steps, batch size and seed; then
this script rolls it out itself over --episodes evaluation episodes (seeds 0..N-1, the same for every policy)
to record success *and which way round the pillar each episode went*, times one action chunk (median, same
observation, peers one after the other in this process), and samples --chunks action chunks from the same
start observation for the picture (two committed lobes vs one averaged path).

    python scripts/benchmark_ring.py --steps 3000                       # all peers
    python scripts/benchmark_ring.py --steps 300 --episodes 5 --policies ddpm_head act   # a quick look

Writes benchmarks/ring.json and benchmarks/ring_chunks.png. Trained runs are kept under
outputs/benchmark_ring/<policy>-<steps> and reused when the script is rerun.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
TASK = "PointMaze_Ring-v3"

# Each peer's lerobot-train flags. Sizes: ddpm_head's defaults; LeRobot diffusion at our U-Net size and
# horizon with DDIM-10 (its 250M-parameter default is timed in benchmark_latency.py; training it on a
# 2-core CPU is out of budget); ACT with and without its VAE, chunk 16, 8 actions executed, as ours.
PEERS = {
    "ddpm_head": ["--policy.type=ddpm_head"],
    "ddpm_head_unet": ["--policy.type=ddpm_head", "--policy.denoiser_type=unet", "--policy.down_dims=[64,128,256]"],
    "diffusion": [
        "--policy.type=diffusion", "--policy.down_dims=[64,128,256]", "--policy.horizon=16",
        "--policy.n_action_steps=8", "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10",
        "--policy.pretrained_backbone_weights=null", "--policy.drop_n_last_frames=7",
    ],
    "act": ["--policy.type=act", "--policy.chunk_size=16", "--policy.n_action_steps=8", "--policy.pretrained_backbone_weights=null"],
    "act_no_vae": [
        "--policy.type=act", "--policy.chunk_size=16", "--policy.n_action_steps=8", "--policy.use_vae=false",
        "--policy.pretrained_backbone_weights=null",
    ],
    # ACT's default transformer (dim 512, ~50 M parameters) takes ~2.5 s a step on this 2-core CPU; these
    # are the same policies at a size that trains within the budget (dim 128, feed-forward 512).
    "act_small": [
        "--policy.type=act", "--policy.chunk_size=16", "--policy.n_action_steps=8", "--policy.dim_model=128",
        "--policy.n_heads=4", "--policy.dim_feedforward=512", "--policy.pretrained_backbone_weights=null",
    ],
    "act_small_no_vae": [
        "--policy.type=act", "--policy.chunk_size=16", "--policy.n_action_steps=8", "--policy.dim_model=128",
        "--policy.n_heads=4", "--policy.dim_feedforward=512", "--policy.use_vae=false",
        "--policy.pretrained_backbone_weights=null",
    ],
}  # fmt: skip


def record(data: Path, episodes: int) -> None:
    if (data / "meta" / "info.json").is_file():
        return
    subprocess.run([str(BIN / "ddpm-head-record"), "--task", TASK, "--episodes", str(episodes), "--root", str(data),
                    "--repo-id", "local/pointmaze_ring", "--no-progress"], check=True)  # fmt: skip


def train(name: str, data: Path, out: Path, steps: int, batch: int, seed: int) -> dict:
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    meta = out / "benchmark_train.json"
    if ckpt.is_dir() and meta.is_file():
        return json.loads(meta.read_text())
    cmd = [str(BIN / "lerobot-train"), *PEERS[name], "--dataset.repo_id=local/pointmaze_ring", f"--dataset.root={data}",
           f"--steps={steps}", f"--batch_size={batch}", f"--seed={seed}", f"--save_freq={steps}", "--log_freq=100",
           "--num_workers=2", "--policy.device=cpu", "--policy.push_to_hub=false", f"--output_dir={out}"]  # fmt: skip
    print("$", " ".join(cmd), flush=True)
    log = out.parent / f"{out.name}.log"
    t0 = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        sys.exit(f"training {name} failed; see {log}")
    info = {"train_s": wall, "samples_per_s": steps * batch / wall, "peak_rss_mb": usage.ru_maxrss / 1024}
    meta.write_text(json.dumps(info))
    return info


def load(ckpt: Path):
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    cfg = PreTrainedConfig.from_pretrained(ckpt)
    cfg.device = "cpu"
    policy = get_policy_class(cfg.type).from_pretrained(ckpt, config=cfg).eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ckpt))
    return policy, pre, post


def rollout(policy, pre, post, env, seed: int) -> dict:
    """One episode; the route is which side of the pillar (x < 0: left, x > 0: right) the agent passes it."""
    from lerobot.envs.utils import preprocess_observation

    obs, _ = env.reset(seed=seed)
    policy.reset()
    xs_at_pillar, success = [], False
    for _ in range(env.spec.max_episode_steps or 300):
        batch = pre(preprocess_observation({k: v[None] for k, v in obs.items()}))
        with torch.inference_mode():
            action = post(policy.select_action(batch))
        obs, _, term, trunc, info = env.step(action[0].numpy())
        x, y = float(obs["agent_pos"][0]), float(obs["agent_pos"][1])
        if abs(y) < 0.5:
            xs_at_pillar.append(x)
        success = bool(info.get("is_success", False))
        if term or trunc:
            break
    side = "none"
    if xs_at_pillar:
        x = float(np.median(xs_at_pillar))
        side = "left" if x < -0.4 else "right" if x > 0.4 else "middle"
    return {"success": success, "route": side}


def chunk_latency_ms(policy, pre, obs, calls=50, warmup=5) -> float:
    from lerobot.envs.utils import preprocess_observation

    batch = pre(preprocess_observation({k: v[None] for k, v in obs.items()}))
    times = []
    for k in range(calls + warmup):
        policy.reset()
        t0 = time.perf_counter()
        with torch.inference_mode():
            policy.select_action(batch)  # an empty queue: this samples one whole chunk
        if k >= warmup:
            times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def sample_chunks(policy, pre, post, obs, n: int) -> np.ndarray:
    """n chunks from the same start observation, unnormalised: (n, n_action_steps, 2).

    After a reset, `select_action` plans one chunk and then pops it step by step: calling it n_action_steps
    times returns exactly one sampled chunk, for every LeRobot policy alike.
    """
    from lerobot.envs.utils import preprocess_observation

    batch = pre(preprocess_observation({k: v[None] for k, v in obs.items()}))
    steps = policy.config.n_action_steps
    out = []
    torch.manual_seed(0)
    for _ in range(n):
        policy.reset()
        with torch.inference_mode():
            out.append(np.stack([post(policy.select_action(batch))[0].numpy() for _ in range(steps)]))
    return np.stack(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", nargs="+", default=list(PEERS), choices=list(PEERS))
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--demos", type=int, default=100)
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--chunks", type=int, default=100)
    p.add_argument("--sampler-axis", action="store_true", help="also sweep ddpm_head's sampler (DDPM-100, DDIM-50..1)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "ring.json")
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    work = ROOT / "outputs" / "benchmark_ring"
    work.mkdir(parents=True, exist_ok=True)
    data = ROOT / "data" / "benchmark_ring"
    record(data, args.demos)

    trained = {name: train(name, data, work / f"{name}-{args.steps}", args.steps, args.batch_size, args.seed) for name in args.policies}

    import gymnasium as gym

    from lerobot_ddpm_head.envs.configs import PointMazeEnvConfig

    env_cfg = PointMazeEnvConfig(task=TASK)
    env = gym.make(env_cfg.gym_id, **env_cfg.gym_kwargs)
    start_obs, _ = env.reset(seed=0)
    rows, chunks = [], {}
    for name in args.policies:
        policy, pre, post = load(work / f"{name}-{args.steps}" / "checkpoints" / "last" / "pretrained_model")
        episodes = [rollout(policy, pre, post, env, seed) for seed in range(args.episodes)]
        routes = {side: sum(e["route"] == side for e in episodes) for side in ("left", "right", "middle", "none")}
        n_ok = sum(e["success"] for e in episodes)
        row = {
            "policy": name, "success": n_ok / len(episodes), "routes": routes,
            "left_share_of_routed": routes["left"] / max(routes["left"] + routes["right"], 1),
            "chunk_latency_ms": round(chunk_latency_ms(policy, pre, start_obs), 3),
            # trainable parameters (ddpm_head also holds an EMA twin of its network, not counted)
            "params": sum(q.numel() for q in (policy.model if hasattr(policy, "ema_model") else policy).parameters()),
            **{k: round(v, 2) for k, v in trained[name].items()},
        }  # fmt: skip
        rows.append(row)
        chunks[name] = sample_chunks(policy, pre, post, start_obs, args.chunks)
        print(json.dumps(row), flush=True)
        if name == "ddpm_head" and args.sampler_axis:
            axis = []
            for sched, steps in (("DDPM", 100), ("DDIM", 50), ("DDIM", 20), ("DDIM", 10), ("DDIM", 5), ("DDIM", 2), ("DDIM", 1)):
                policy.config.noise_scheduler_type, policy.config.num_inference_steps = sched, steps
                eps = [rollout(policy, pre, post, env, seed) for seed in range(args.episodes)]
                point = {"sampler": sched, "steps": steps, "success": sum(e["success"] for e in eps) / len(eps),
                         "left": sum(e["route"] == "left" for e in eps), "right": sum(e["route"] == "right" for e in eps),
                         "chunk_latency_ms": round(chunk_latency_ms(policy, pre, start_obs), 3)}  # fmt: skip
                axis.append(point)
                print(json.dumps(point), flush=True)
            row["sampler_axis"] = axis
    env.close()

    import lerobot

    result = {
        "command": "python scripts/benchmark_ring.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "task": TASK, "steps": args.steps, "batch_size": args.batch_size, "seed": args.seed, "demos": args.demos,
        "episodes": args.episodes,
        "machine": {"processor": platform.processor() or platform.machine(), "torch_threads": torch.get_num_threads(),
                    "torch": torch.__version__, "lerobot": lerobot.__version__},
        "rows": rows,
    }  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    plot(chunks, rows, args.out.with_name("ring_chunks.png"))
    axis = next((r["sampler_axis"] for r in rows if "sampler_axis" in r), None)
    if axis:
        plot_axis(axis, args.out.with_name("ring_sampler_axis.png"))
    print(f"saved {args.out}")
    return 0


def plot(chunks: dict, rows: list, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(chunks), figsize=(3.2 * len(chunks), 3.4), squeeze=False)
    for ax, (name, c) in zip(axes[0], chunks.items(), strict=True):
        path = np.cumsum(c, axis=1)  # cumulative action ≈ direction of travel (actions are forces)
        for traj in path:
            ax.plot(traj[:, 0], traj[:, 1], alpha=0.25, lw=1)
        row = next(r for r in rows if r["policy"] == name)
        ax.set_title(f"{name}\nsuccess {row['success']:.0%}, left {row['routes']['left']} / right {row['routes']['right']}", fontsize=9)
        ax.scatter([0], [0], c="k", s=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("Σ action x")
    axes[0][0].set_ylabel("Σ action y")
    fig.suptitle(f"{len(next(iter(chunks.values())))} chunks sampled from the same start observation (ring maze)", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=120)


def plot_axis(axis: list, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{a['sampler']}-{a['steps']}" for a in axis]
    fig, ax1 = plt.subplots(figsize=(6.5, 3.5))
    ax1.bar(labels, [100 * a["success"] for a in axis], color="tab:blue", alpha=0.7)
    ax1.set_ylabel("success (%)", color="tab:blue")
    ax2 = ax1.twinx()
    ax2.plot(labels, [a["chunk_latency_ms"] for a in axis], "o-", color="tab:red")
    ax2.set_ylabel("ms per chunk (median)", color="tab:red")
    ax2.set_yscale("log")
    ax1.set_title("ddpm_head on the ring maze: success and latency vs sampler steps (same weights)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
