"""ddpm_head's distilled 1–2 step student against its teacher's own samplers, per task and teacher seed.

For every task and seed: the teacher is benchmark.py's `ddpm_head` run (trained if missing, same config,
steps and seed), the student is what `ddpm-head-distill --teacher <it>` trains — the same lerobot-train
setup (`distill_cli.student_flags`), through the benchmark's trainer (`benchmarking/train.py`: LeRobot's own
update, samples read once) — for --fraction of the teacher's steps. Then, with the same evaluation seeds
(LeRobot's eval_policy seeded as lerobot-eval, --episodes episodes): the teacher at DDPM-100, DDIM-10,
DDIM-2, DDIM-1 and the student at 1 and 2 steps. In one process afterwards, one sampler after the other:
each one's chunk latency (median of 50, batch 1, one core), and from the ring's start observation 100
chunks per sampler (left / right / between / std of Σx, as scripts/ring_chunks.py) and their picture.

    python scripts/benchmark_distillation.py                       # 4 tasks x 3 seeds
    python scripts/benchmark_distillation.py --tasks PointMaze_Ring-v3 --seeds 1000
    python scripts/benchmark_distillation.py --report-only

Writes benchmarks/distillation.{json,md}, benchmarks/distillation_<task>.png, benchmarks/distillation_ring_chunks.png.
Finished runs under outputs/benchmark are reused. Run with OMP_NUM_THREADS=1 and MUJOCO_GL=egl.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import RING, WORK, Run, _worker, evaluate, record, train  # noqa: E402
from benchmarking.peers import ROOT, TASKS, task_config  # noqa: E402

from lerobot_ddpm_head.distill_cli import DEFAULT_STEPS_FRACTION, student_flags  # noqa: E402

STUDENT = "ddpm_head_student"
TEACHER_SAMPLERS = [("DDPM", 100), ("DDIM", 10), ("DDIM", 2), ("DDIM", 1)]
STUDENT_SAMPLERS = [("DDIM", 1), ("DDIM", 2)]


def sampler_name(who: str, kind: str, steps: int) -> str:
    return f"student {steps}-step" if who == "student" else f"teacher {kind}-{steps}"


def eval_name(who: str, kind: str, steps: int) -> str:
    """The evaluation's file stem: a run's own default sampler (teacher DDIM-10, student 1 step) is its eval.json."""
    default = (who, kind, steps) in (("teacher", "DDIM", 10), ("student", "DDIM", 1))
    return "eval" if default else f"eval-{kind}-{steps}"


def train_student(teacher: Run, student: Run) -> None:
    if (student.dir / "train.json").is_file():
        return
    if student.dir.exists():
        shutil.rmtree(student.dir)
    flags = student_flags(teacher.checkpoint, student.steps)
    config_path = flags[0].removeprefix("--config_path=")
    spec = {
        "config_path": config_path,
        "flags": [f for f in flags[1:] if not f.startswith("--output_dir")],
        "output_dir": str(student.dir),
        "cache_dir": str(WORK / "cache"),
    }
    t0 = time.perf_counter()
    _worker("benchmarking.train", spec, student.dir.parent / f"{student.dir.name}.train.log")
    print(f"distilled {student} in {time.perf_counter() - t0:.0f} s", flush=True)


def sampler_evals(run: Run, who: str, episodes: int) -> dict[str, dict]:
    """{sampler name: eval result}; the teacher's DDIM-10 is its default evaluation (eval.json)."""
    out = {}
    for kind, steps in TEACHER_SAMPLERS if who == "teacher" else STUDENT_SAMPLERS:
        name = eval_name(who, kind, steps)
        overrides = {} if name == "eval" else {"noise_scheduler_type": kind, "num_inference_steps": steps}
        out[sampler_name(who, kind, steps)] = evaluate(run, episodes, overrides, name)
    return out


def pairs(tasks: list[str], seeds: list[int], fraction: float) -> list[tuple[Run, Run]]:
    result = []
    for seed in seeds:
        for task in tasks:
            steps = json.loads(task_config(task).read_text())["steps"]
            teacher = Run(task, "ddpm_head", steps, seed)
            result.append((teacher, Run(task, STUDENT, max(1, round(fraction * steps)), seed)))
    return result


def measure(teacher: Run, student: Run, n_chunks: int) -> dict:
    """Chunk latency of every sampler, one after the other in this process; on the ring also the 100 chunks."""
    from benchmarking.evaluate import load_policy
    from benchmarking.report import chunk_latency_ms, sample_chunks, start_batch
    from ring_chunks import route_table

    torch.set_num_threads(1)
    latency, routes, chunks = {}, {}, {}
    for who, run, samplers in (("teacher", teacher, TEACHER_SAMPLERS), ("student", student, STUDENT_SAMPLERS)):
        policy, pre, post = load_policy(run.checkpoint)
        batch = start_batch(run.task, pre)
        for kind, steps in samplers:
            policy.config.noise_scheduler_type, policy.config.num_inference_steps = kind, steps
            name = sampler_name(who, kind, steps)
            latency[name] = round(chunk_latency_ms(policy, batch), 3)
            if run.task == RING:
                c = sample_chunks(policy, post, batch, n_chunks)
                routes[name], chunks[name] = route_table(c), c
    return {"latency_ms": latency, "routes": routes, "chunks": chunks}


def report(runs: list[tuple[Run, Run]], n_chunks: int, out: Path, command: str) -> dict:
    from benchmarking.report import _plt

    rows, by_task = [], {}
    for teacher, student in runs:
        if not all((r.dir / "train.json").is_file() for r in (teacher, student)):
            continue
        evals = {}
        for who, run, samplers in (("teacher", teacher, TEACHER_SAMPLERS), ("student", student, STUDENT_SAMPLERS)):
            for kind, steps in samplers:
                f = run.dir / f"{eval_name(who, kind, steps)}.json"
                if f.is_file():
                    evals[sampler_name(who, kind, steps)] = json.loads(f.read_text())
        t_train = json.loads((teacher.dir / "train.json").read_text())
        s_train = json.loads((student.dir / "train.json").read_text())
        by_task.setdefault(teacher.task, []).append((teacher, student, evals, t_train, s_train))
    ring_picture = {}
    for task, seeds in by_task.items():
        first_teacher, first_student = seeds[0][0], seeds[0][1]
        m = measure(first_teacher, first_student, n_chunks)  # latency: the first seed's checkpoints, one process
        # the ring's start chunks for every seed (the picture: the first seed's)
        start_tables = (
            [m["routes"]] + [measure(t, s, n_chunks)["routes"] for t, s, *_ in seeds[1:]] if task == RING else []
        )
        names = list(m["latency_ms"])
        for name in names:
            successes = [ev[name]["success"] for _, _, ev, _, _ in seeds if name in ev]
            row = {
                "task": task,
                "sampler": name,
                "success_per_seed": [round(x, 3) for x in successes],
                "success_mean": round(statistics.mean(successes), 3) if successes else None,
                "chunk_ms": m["latency_ms"][name],
                "seeds": [t.seed for t, *_ in seeds],
            }
            if task == RING:
                routes = [ev[name].get("routes") for _, _, ev, _, _ in seeds if name in ev]
                row["episode_routes_LR"] = [[r["left"], r["right"]] for r in routes if r]
                row["start_chunks"] = m["routes"][name]
                row["start_chunks_per_seed"] = [t[name] for t in start_tables]
            rows.append(row)
        if task == RING:
            ring_picture = m["chunks"]
        for teacher, _, _, t_train, s_train in seeds:
            rows.append(
                {
                    "task": task,
                    "sampler": f"training time s{teacher.seed}",
                    "teacher_train_s": t_train["train_s"],
                    "teacher_steps": t_train["steps"],
                    "student_train_s": s_train["train_s"],
                    "student_steps": s_train["steps"],
                    "ratio": round(s_train["train_s"] / t_train["train_s"], 3),
                }
            )
    plt = _plt()
    out.parent.mkdir(parents=True, exist_ok=True)
    for task in by_task:
        task_rows = [r for r in rows if r["task"] == task and "chunk_ms" in r]
        fig, ax = plt.subplots(figsize=(5.2, 3.6))
        for r in task_rows:
            ys = r["success_per_seed"]
            if not ys:
                continue
            mean = statistics.mean(ys)
            color = "C3" if r["sampler"].startswith("student") else "C0"
            ax.errorbar([r["chunk_ms"]], [100 * mean], yerr=[[100 * (mean - min(ys))], [100 * (max(ys) - mean)]],
                        fmt="o", color=color, capsize=3)  # fmt: skip
            ax.annotate(
                r["sampler"], (r["chunk_ms"], 100 * mean), textcoords="offset points", xytext=(5, 4), fontsize=7
            )
        ax.set_xscale("log")
        ax.set_xlabel("chunk latency, ms (batch 1, one CPU core)")
        ax.set_ylabel(f"success, % (mean, min–max over {len(by_task[task])} seeds)")
        ax.set_title(f"{task}: distilled student vs the teacher's samplers", fontsize=9)
        fig.tight_layout()
        fig.savefig(out.parent / f"distillation_{task}.png", dpi=120)
        plt.close(fig)
    if ring_picture:
        fig, axes = plt.subplots(1, len(ring_picture), figsize=(2.6 * len(ring_picture), 2.9), squeeze=False)
        ring_rows = {r["sampler"]: r for r in rows if r["task"] == RING and "start_chunks" in r}
        for ax, (name, c) in zip(axes[0], ring_picture.items(), strict=True):
            for traj in np.cumsum(c, axis=1):
                ax.plot(traj[:, 0], traj[:, 1], alpha=0.25, lw=1)
            t = ring_rows[name]["start_chunks"]
            ax.set_title(f"{name}\nL {t['left']:.0%} R {t['right']:.0%} between {t['between']:.0%}", fontsize=8)
            ax.set_aspect("equal", adjustable="datalim")
        fig.suptitle(f"{n_chunks} chunks from the ring maze's start observation (teacher seed {by_task[RING][0][0].seed})",
                     fontsize=9)  # fmt: skip
        fig.tight_layout()
        fig.savefig(out.parent / "distillation_ring_chunks.png", dpi=120)
        plt.close(fig)
    result = {
        "command": command,
        "machine": {"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()},
        "rows": rows,
    }
    out.write_text(json.dumps(result, indent=2))
    out.with_suffix(".md").write_text(markdown(rows))
    print(markdown(rows))
    return result


def markdown(rows: list[dict]) -> str:
    lines = ["| task | sampler | success (mean; per seed) | chunk ms | ring start, per seed: L/R/between, std Σx | ring episodes L/R |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        if "chunk_ms" not in r:
            continue
        per_seed = "/".join(f"{100 * x:.0f}" for x in r["success_per_seed"])
        success = f"{100 * r['success_mean']:.0f} % ({per_seed})" if r["success_mean"] is not None else ""
        start = ""
        if "start_chunks_per_seed" in r:
            start = "; ".join(
                f"{100 * s['left']:.0f}/{100 * s['right']:.0f}/{100 * s['between']:.0f} %, {s['std_sum_x']:.1f}"
                for s in r["start_chunks_per_seed"]
            )
        episodes = ", ".join(f"{a}/{b}" for a, b in r.get("episode_routes_LR", []))
        lines.append(f"| {r['task']} | {r['sampler']} | {success} | {r['chunk_ms']:.2f} | {start} | {episodes} |")
    lines += [
        "",
        "| task | teacher seed | teacher steps, s | student steps, s | student / teacher time |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        if "ratio" in r:
            lines.append(
                f"| {r['task']} | {r['sampler'].rsplit('s', 1)[-1]} | {r['teacher_steps']}, {r['teacher_train_s']:.0f} | "
                f"{r['student_steps']}, {r['student_train_s']:.0f} | {r['ratio']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=TASKS, choices=TASKS)
    p.add_argument("--seeds", nargs="+", type=int, default=[1000, 1001, 1002])
    p.add_argument("--fraction", type=float, default=DEFAULT_STEPS_FRACTION, help="student steps / teacher steps")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--jobs", type=int, default=2, help="runs at once (one core each)")
    p.add_argument("--chunks", type=int, default=100)
    p.add_argument("--report-only", action="store_true")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "distillation.json")
    args = p.parse_args(argv)
    runs = pairs(args.tasks, args.seeds, args.fraction)
    if not args.report_only:
        for task in args.tasks:
            record(task)

        def job(pair: tuple[Run, Run]) -> None:
            teacher, student = pair
            train(teacher)
            train_student(teacher, student)
            sampler_evals(teacher, "teacher", args.episodes)
            sampler_evals(student, "student", args.episodes)

        with ThreadPoolExecutor(args.jobs) as pool:
            for f in [pool.submit(job, r) for r in runs]:
                f.result()
    command = "python scripts/benchmark_distillation.py " + " ".join(sys.argv[1:] if argv is None else argv)
    report(runs, args.chunks, args.out, command)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
