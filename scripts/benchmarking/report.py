"""The benchmark's report: one table from every finished run, latencies timed side by side, the plots."""

from __future__ import annotations

import json
import statistics
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from .evaluate import env_config, load_policy
from .peers import env_spec

RING = "PointMaze_Ring-v3"
# the ring policies whose 100 chunks from one start observation are drawn (the two-route picture)
CHUNK_POLICIES = ("ddpm_head", "diffusion", "diffusion_x0", "act", "act_no_vae", "act_no_vae_lr1e-4")


# the summary table's columns, where present: ours, each peer at its best setting measured here, the defaults
SUMMARY_POLICIES = {
    "ddpm_head": "ddpm_head",
    "diffusion_x0": "LeRobot diffusion, x₀",
    "act_no_vae_lr1e-4": "ACT, no VAE, lr 1e-4",
    "diffusion": "diffusion, ε (default)",
    "act": "ACT (default)",
}


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate k/n (95 % at z = 1.96).

    p̂ = k/n; centre (p̂ + z²/2n) / (1 + z²/n), half-width z √(p̂(1 − p̂)/n + z²/4n²) / (1 + z²/n). Unlike
    p̂ ± z √(p̂(1 − p̂)/n) it stays inside [0, 1] and does not collapse to a point at 0 % or 100 %.
    """
    if n <= 0:
        raise ValueError(f"an interval needs at least one episode, got n={n}")
    p, z2 = successes / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, float(centre - half)), min(1.0, float(centre + half))


def finished_runs(work: Path) -> dict[tuple[str, str, int], list[Path]]:
    """{(task, policy, steps): [run dirs, by seed]} for every run with a training and an evaluation record."""
    groups = defaultdict(list)
    for d in sorted(work.glob("*/*-s*")):
        if d.is_dir() and (d / "train.json").is_file() and (d / "eval.json").is_file():
            policy, steps, _seed = d.name.rsplit("-", 2)
            groups[(d.parent.name, policy, int(steps))].append(d)
    return dict(groups)


def start_batch(task: str, pre, **env_fields) -> dict:
    """The preprocessed first observation of evaluation seed 0 (batch 1): every policy gets the same.

    `env_fields` are env config fields (e.g. obs_type="pixels_agent_pos" for a policy that sees the cameras).
    """
    import gymnasium as gym
    from lerobot.envs.utils import preprocess_observation

    cfg = env_config(task, **env_fields)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    obs, _ = env.reset(seed=0)
    env.close()
    batched = {k: {c: im[None] for c, im in v.items()} if isinstance(v, dict) else v[None] for k, v in obs.items()}
    return pre(preprocess_observation(batched))  # a camera dict ("pixels": {view: image}) becomes one key a view


def chunk_latency_ms(policy, batch: dict, calls: int = 50, warmup: int = 5) -> float:
    """Median wall time of one `select_action` on an empty queue, i.e. of planning one whole chunk."""
    times = []
    for k in range(calls + warmup):
        policy.reset()
        t0 = time.perf_counter()
        with torch.inference_mode():
            policy.select_action(batch)
        if k >= warmup:
            times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def sample_chunks(policy, post, batch: dict, n: int) -> np.ndarray:
    """n chunks planned from the same observation, unnormalised: (n, n_action_steps, action_dim).

    After a reset `select_action` plans one chunk and pops it an action at a time, so n_action_steps
    calls return exactly one sampled chunk — the same for every LeRobot policy.
    """
    torch.manual_seed(0)
    out = []
    for _ in range(n):
        policy.reset()
        with torch.inference_mode():
            out.append(
                np.stack([post(policy.select_action(batch))[0].numpy() for _ in range(policy.config.n_action_steps)])
            )
    return np.stack(out)


def _eval_axis(run_dir: Path, prefix: str) -> list[tuple[str, dict]]:
    files = [p for p in sorted(run_dir.glob(f"eval-{prefix}*.json")) if not p.name.endswith(".spec.json")]
    return [(p.stem.removeprefix(f"eval-{prefix}"), json.loads(p.read_text())) for p in files]


def report(work: Path, out: Path, n_chunks: int, command: str, machine: dict) -> dict:
    import lerobot

    groups = finished_runs(work)
    if not groups:
        raise SystemExit(f"no finished runs under {work}; run scripts/benchmark.py without --report-only first")
    rows, chunks, axes = [], {}, {}
    torch.set_num_threads(1)
    for task in sorted({t for t, _, _ in groups}, key=lambda t: (t != RING, t)):
        batch = None
        for (t, policy_name, steps), dirs in sorted(groups.items()):
            if t != task:
                continue
            trains = [json.loads((d / "train.json").read_text()) for d in dirs]
            evals = [json.loads((d / "eval.json").read_text()) for d in dirs]
            success = [e["success"] for e in evals]
            wins = sum(sum(e["per_episode_success"]) for e in evals)
            episodes = sum(len(e["per_episode_success"]) for e in evals)
            policy, pre, post = load_policy(dirs[0] / "checkpoints" / "last" / "pretrained_model")
            if batch is None:  # the same observation for all of a task's policies
                env_task, env_fields = env_spec(task)
                batch = start_batch(env_task, pre, **env_fields)
            row = {
                "task": task,
                "policy": policy_name,
                "steps": steps,
                "seeds": len(dirs),
                "success_mean": float(np.mean(success)),
                "success_min": min(success),
                "success_max": max(success),
                "success_per_seed": success,
                "episodes": evals[0]["episodes"],
                # over all episodes of all seeds: the evaluation noise, not the spread between training seeds
                "success_ci95": [round(b, 4) for b in wilson_interval(wins, episodes)],
                "chunk_latency_ms": round(chunk_latency_ms(policy, batch), 3),
                "n_action_steps": policy.config.n_action_steps,
                # ddpm_head trains each loaded sample at K noise levels per step (noise_samples_per_item)
                "noise_draws_per_sample": getattr(policy.config, "noise_samples_per_item", 1),
                "train_samples_per_s": statistics.median(t["samples_per_s"] for t in trains),
                "train_peak_rss_mb": statistics.median(t["peak_rss_mb"] for t in trains),
                "params": trains[0]["params"],
            }
            if "routes" in evals[0]:
                row["routes"] = {k: sum(e["routes"][k] for e in evals) for k in evals[0]["routes"]}
                routed = row["routes"]["left"] + row["routes"]["right"]
                row["left_share"] = round(row["routes"]["left"] / routed, 3) if routed else None
            rows.append(row)
            print(json.dumps(row), flush=True)
            if task == RING and policy_name in CHUNK_POLICIES:
                chunks[policy_name] = (sample_chunks(policy, post, batch, n_chunks), row)
            for prefix, field in (("DD", "sampler"), ("guidance-", "guidance_scale")):
                points = _eval_axis(dirs[0], prefix)
                if not points:
                    continue
                axis = []
                for label, res in points:
                    p2, _, _ = load_policy(dirs[0] / "checkpoints" / "last" / "pretrained_model", res["overrides"])
                    axis.append(
                        {
                            field: ("DD" + label) if prefix == "DD" else float(label),
                            "success": res["success"],
                            "episodes": res["episodes"],
                            "routes": res.get("routes"),
                            "chunk_latency_ms": round(chunk_latency_ms(p2, batch), 3),
                        }
                    )
                if prefix == "DD":
                    axis.sort(key=lambda a: -int(a["sampler"].split("-")[1]))
                else:
                    axis.sort(key=lambda a: a["guidance_scale"])
                axes[f"{task}/{policy_name}/{field}"] = axis
    result = {
        "command": command,
        "machine": {
            **machine,
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "lerobot": lerobot.__version__,
        },
        "protocol": "train: benchmarking/train.py (lerobot-train's setup and update_policy, samples read once); "
        "success: LeRobot eval_policy, start_seed 1000, 95 % Wilson interval over the episodes of all seeds; latency: batch 1, median of 50 select_action "
        "calls on an empty queue after 5 warm-up, same observation, one policy after the other",
        "rows": rows,
        "axes": axes,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    (out.with_suffix(".md")).write_text(markdown(rows, axes))
    out.with_name(out.stem + "_summary.md").write_text(summary_markdown(rows))
    plot_success(rows, out.with_name(f"{out.stem}_success.png"))
    for field in ("sampler", "guidance_scale"):
        these = {k: a for k, a in axes.items() if k.endswith("/" + field)}
        if these:
            plot_axis(field, these, out.with_name(f"{out.stem}_{field}_axis.png"))
    if chunks:
        plot_chunks(chunks, out.with_name(f"{out.stem}_ring_chunks.png"))
    print(markdown(rows, axes))
    print(f"saved {out}")
    return result


def markdown(rows: list[dict], axes: dict) -> str:
    lines = ["| task | policy | steps | seeds × episodes | success (mean, min–max) | 95 % interval | routes L/R | chunk ms | train samples/s (× K draws) | peak MB | params |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        spread = f" ({100 * r['success_min']:.0f}–{100 * r['success_max']:.0f})" if r["seeds"] > 1 else ""
        routes = f"{r['routes']['left']}/{r['routes']['right']}" if "routes" in r else ""
        draws = f" (× {r['noise_draws_per_sample']})" if r["noise_draws_per_sample"] > 1 else ""
        lo, hi = r["success_ci95"]
        lines.append(f"| {r['task']} | {r['policy']} | {r['steps']} | {r['seeds']} × {r['episodes']} | {100 * r['success_mean']:.0f} %{spread} | "
                     f"{100 * lo:.0f}–{100 * hi:.0f} % | {routes} | {r['chunk_latency_ms']:.1f} | {r['train_samples_per_s']:.0f}{draws} | {r['train_peak_rss_mb']:.0f} | "
                     f"{r['params'] / 1e6:.2f} M |")  # fmt: skip
    for key, axis in axes.items():
        field = key.split("/")[-1]
        lines += ["", f"{key}:", "", f"| {field} | success | routes L/R | chunk ms |", "|---|---|---|---|"]
        for a in axis:
            routes = f"{a['routes']['left']}/{a['routes']['right']}" if a.get("routes") else ""
            lines.append(f"| {a[field]} | {100 * a['success']:.0f} % | {routes} | {a['chunk_latency_ms']:.1f} |")
    return "\n".join(lines) + "\n"


def summary_markdown(rows: list[dict]) -> str:
    """Per task, success with its 95 % interval and seed count for ours and each peer; chunk latency."""
    present = [p for p in SUMMARY_POLICIES if any(r["policy"] == p for r in rows)]
    head = " | ".join(SUMMARY_POLICIES[p] for p in present)
    lines = [f"| task (steps) | {head} | chunk ms ({', '.join(present)}) |", "|---|" + "---|" * (len(present) + 1)]
    for task in dict.fromkeys(r["task"] for r in rows):
        by = {r["policy"]: r for r in rows if r["task"] == task}
        steps = next(iter(by.values()))["steps"]
        cells = []
        for p in present:
            r = by.get(p)
            if r is None:
                cells.append("not run")
                continue
            lo, hi = r["success_ci95"]
            routes = ""
            if r.get("left_share") is not None:
                routes = f", {100 * r['left_share']:.0f} % left"
            seeds = f"{r['seeds']} seed" + ("s" if r["seeds"] > 1 else "")
            cells.append(f"{100 * r['success_mean']:.0f} % [{100 * lo:.0f}–{100 * hi:.0f}], {seeds}{routes}")
        latency = " / ".join(f"{by[p]['chunk_latency_ms']:.1f}" if p in by else "–" for p in present)
        lines.append(f"| {task} ({steps}) | " + " | ".join(cells) + f" | {latency} |")
    return "\n".join(lines) + "\n"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_success(rows: list[dict], png: Path) -> None:
    plt = _plt()
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.6 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        rs = [r for r in rows if r["task"] == task]
        labels = [f"{r['policy']}\n{r['steps']} st, {r['seeds']} s" for r in rs]
        mean = np.array([100 * r["success_mean"] for r in rs])
        err = np.array(  # the 95 % interval over all episodes
            [
                [100 * (r["success_mean"] - r["success_ci95"][0]) for r in rs],
                [100 * (r["success_ci95"][1] - r["success_mean"]) for r in rs],
            ]
        )
        colors = ["tab:blue" if r["policy"].startswith("ddpm_head") else "tab:gray" for r in rs]
        ax.bar(range(len(rs)), mean, yerr=err, color=colors, capsize=3)
        ax.set_xticks(range(len(rs)), labels, rotation=60, ha="right", fontsize=7)
        ax.set_ylim(0, 105)
        ax.set_title(task, fontsize=9)
    axes[0][0].set_ylabel(f"success over {rows[0]['episodes']} episodes a seed (%)\nmean, 95 % interval")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def plot_axis(field: str, axes: dict[str, list[dict]], png: Path) -> None:
    """One panel per task: success (bars) and chunk latency (line, log scale) along the axis."""
    plt = _plt()
    fig, panels = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.4), squeeze=False)
    for ax1, (key, axis) in zip(panels[0], axes.items(), strict=True):
        labels = [str(a[field]) for a in axis]
        ax1.bar(labels, [100 * a["success"] for a in axis], color="tab:blue", alpha=0.7)
        ax1.set_ylim(0, 105)
        ax1.set_ylabel("success (%)", color="tab:blue")
        ax1.set_xlabel(field)
        ax1.tick_params(axis="x", labelsize=7, rotation=45)
        ax2 = ax1.twinx()
        ax2.plot(labels, [a["chunk_latency_ms"] for a in axis], "o-", color="tab:red")
        ax2.set_ylabel("ms per chunk (median)", color="tab:red")
        ax2.set_yscale("log")
        ax1.set_title(key.rsplit("/", 1)[0], fontsize=9)
    episodes = next(iter(axes.values()))[0]["episodes"]
    fig.suptitle(
        f"ddpm_head: success and chunk latency against {field} (same weights, {episodes} episodes)", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def plot_chunks(chunks: dict, png: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, len(chunks), figsize=(3.2 * len(chunks), 3.4), squeeze=False)
    for ax, (name, (c, row)) in zip(axes[0], chunks.items(), strict=True):
        path = np.cumsum(c, axis=1)  # cumulative action ≈ direction of travel (PointMaze actions are forces)
        for traj in path:
            ax.plot(traj[:, 0], traj[:, 1], alpha=0.25, lw=1)
        routes = row.get("routes", {})
        ax.set_title(
            f"{name}\nsuccess {row['success_mean']:.0%}, left {routes.get('left')} / right {routes.get('right')}",
            fontsize=9,
        )
        ax.scatter([0], [0], c="k", s=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("Σ action x")
    axes[0][0].set_ylabel("Σ action y")
    fig.suptitle(
        f"{len(next(iter(chunks.values()))[0])} chunks sampled from the same start observation (ring maze)", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
