"""ddpm_head against LeRobot's `diffusion` and `act`: success, latency, training speed, two-route fidelity.

For every (task, policy, seed) asked for: train on the task's recorded dataset with the same flags,
budget and seed policy (`benchmarking/train.py`: lerobot-train's own setup and update, samples read
once), then evaluate over --episodes episodes with LeRobot's `eval_policy` (`benchmarking/evaluate.py`:
lerobot-eval's success, same seeds for every policy; on the ring maze also the route of each episode).
A task's dataset is recorded first if its config's dataset.root has none (as the main job records it:
expert demonstrations, successful episodes only). Each run is a subprocess; --jobs of them run at once. Finished runs (outputs/benchmark/...) are reused,
so the command can be repeated, extended with more seeds, or stopped and resumed.

Then the report, from every run found under outputs/benchmark: per task and policy the success over
seeds (mean, min–max, and a 95 % Wilson interval over all their episodes), one chunk's latency (median
of 50 calls after 5 warm-up, same observation, all of a task's policies one after the other in this
process), training samples/s, peak memory, parameters;
the sampler and guidance axes; on the ring maze the routes and a picture of --chunks action chunks
sampled from one start observation. Writes benchmarks/benchmark.json, benchmark.md (every row),
benchmark_summary.md (ours against each peer, the README's table) and benchmarks/*.png.

    python scripts/benchmark.py                                   # everything: 4 tasks x every peer x 3 seeds
    python scripts/benchmark.py --tasks PointMaze_Ring-v3 --policies ddpm_head act --seeds 1000
    python scripts/benchmark.py --sampler-axis --guidance-axis    # + the axes on the ring maze
    python scripts/benchmark.py --tasks PointMaze_Medium-v3-pixels --policies ddpm_head diffusion_x0 --episodes 50
    python scripts/benchmark.py --report-only                     # re-draw from the runs already done

Run with OMP_NUM_THREADS=1 (one core per run) and MUJOCO_GL=egl.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmarking.peers import PEERS, PIXEL_TASKS, ROOT, TASKS, env_spec, flags, task_config  # noqa: E402

WORK = ROOT / "outputs" / "benchmark"
RING = "PointMaze_Ring-v3"
SAMPLER_AXIS = [("DDPM", 100), ("DDIM", 50), ("DDIM", 20), ("DDIM", 10), ("DDIM", 5), ("DDIM", 2), ("DDIM", 1)]
GUIDANCE_AXIS = [0.0, 1.0, 1.5, 2.0, 3.0]
GUIDED = "ddpm_head_cfg"  # ddpm_head trained with condition dropout, for the guidance axis
GUIDED_FLAGS = ["--policy.condition_dropout_prob=0.1"]


@dataclass(frozen=True)
class Run:
    task: str
    policy: str
    steps: int
    seed: int

    @property
    def dir(self) -> Path:
        return WORK / self.task / f"{self.policy}-{self.steps}-s{self.seed}"

    @property
    def checkpoint(self) -> Path:
        return self.dir / "checkpoints" / "last" / "pretrained_model"


def record(task: str) -> None:
    """The task's dataset where its config looks for it, recorded as the main job does if it is missing."""
    from main_job import DEFAULT_DEMOS, DEMOS, RECORD_EXTRA, record_flags

    cfg = json.loads(task_config(task).read_text())
    data = ROOT / cfg["dataset"]["root"]
    if (data / "meta" / "info.json").is_file():
        return
    env_task = cfg["env"]["task"]
    cmd = [str(Path(sys.executable).parent / "ddpm-head-record"), "--task", env_task, "--episodes", str(DEMOS.get(task, DEFAULT_DEMOS)),
           "--root", str(data), "--repo-id", cfg["dataset"]["repo_id"], "--only-success", "--no-progress",
           *record_flags(cfg["env"]), *RECORD_EXTRA.get(task, [])]  # fmt: skip
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def _worker(module: str, spec: dict, log: Path) -> None:
    spec_path = log.with_suffix(".spec.json")
    spec_path.write_text(json.dumps(spec, indent=2))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    with open(log, "w") as f:
        rc = subprocess.run(
            [sys.executable, "-m", module, str(spec_path)],
            cwd=ROOT / "scripts",
            env=env,
            stdout=f,
            stderr=subprocess.STDOUT,
        ).returncode
    if rc != 0:
        raise RuntimeError(f"{module} failed (exit {rc}); see {log}")


def train(run: Run) -> None:
    if (run.dir / "train.json").is_file():
        return
    extra = GUIDED_FLAGS if run.policy == GUIDED else []
    peer = "ddpm_head" if run.policy == GUIDED else run.policy
    if run.dir.exists():  # a run stopped part-way: lerobot refuses an existing output_dir
        import shutil

        shutil.rmtree(run.dir)
    run.dir.parent.mkdir(parents=True, exist_ok=True)
    spec = {
        "config_path": str(task_config(run.task)),
        "flags": [*flags(peer, run.task, run.steps, run.seed), *extra],
        "output_dir": str(run.dir),
        "cache_dir": str(WORK / "cache"),
    }
    t0 = time.perf_counter()
    _worker("benchmarking.train", spec, run.dir.parent / f"{run.dir.name}.train.log")
    print(f"trained {run} in {time.perf_counter() - t0:.0f} s", flush=True)


def evaluate(run: Run, episodes: int, overrides: dict | None = None, name: str = "eval") -> dict:
    out = run.dir / f"{name}.json"
    if not out.is_file():
        env_task, env_fields = env_spec(run.task)
        spec = {
            "checkpoint": str(run.checkpoint),
            "task": env_task,
            "env": env_fields,  # what the policy observes: the cameras of a -pixels config
            "episodes": episodes,
            "out": str(out),
            "overrides": overrides or {},
        }
        _worker("benchmarking.evaluate", spec, run.dir / f"{name}.log")
    result = json.loads(out.read_text())
    print(f"evaluated {run} {name}: {result['success']:.0%}", flush=True)
    return result


def axis_runs(run: Run, episodes: int, sampler: bool, guidance: bool) -> None:
    if sampler and run.policy == "ddpm_head":
        for kind, steps in SAMPLER_AXIS:
            evaluate(
                run, episodes, {"noise_scheduler_type": kind, "num_inference_steps": steps}, f"eval-{kind}-{steps}"
            )
    if guidance and run.policy == GUIDED:
        for scale in GUIDANCE_AXIS:
            evaluate(run, episodes, {"guidance_scale": scale}, f"eval-guidance-{scale}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--tasks",
        nargs="+",
        default=TASKS,
        choices=TASKS + PIXEL_TASKS,
        help=f"ready configs (default: the state tasks; from cameras: {', '.join(PIXEL_TASKS)})",
    )
    p.add_argument("--policies", nargs="+", default=list(PEERS), choices=list(PEERS))
    p.add_argument("--seeds", nargs="+", type=int, default=[1000, 1001, 1002])
    p.add_argument(
        "--steps",
        default="config",
        help="training steps for every policy: a number, or config (each task config's, the default)",
    )
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per run (seeds 1000, 1001, ...)")
    p.add_argument("--jobs", type=int, default=2, help="runs at once (one core each)")
    p.add_argument(
        "--sampler-axis", action="store_true", help="also evaluate ddpm_head (first seed) with DDPM-100 and DDIM-50..1"
    )
    p.add_argument(
        "--guidance-axis",
        action="store_true",
        help=f"also train {GUIDED} (condition dropout 0.1) and sweep guidance_scale",
    )
    p.add_argument("--chunks", type=int, default=100, help="chunks sampled from one start for the ring picture")
    p.add_argument("--report-only", action="store_true")
    p.add_argument("--no-report", action="store_true", help="only train and evaluate (e.g. to queue several parts)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "benchmark.json")
    args = p.parse_args(argv)
    if args.steps != "config" and not args.steps.isdigit():
        p.error(f"--steps={args.steps!r}: give a number of steps or 'config'")

    if not args.report_only:
        runs = []
        for seed in args.seeds:  # seed-major: an interrupted benchmark has every policy at the first seed
            for task in args.tasks:
                steps = (
                    json.loads(task_config(task).read_text())["steps"] if args.steps == "config" else int(args.steps)
                )
                runs += [Run(task, policy, steps, seed) for policy in args.policies]
                if args.guidance_axis:
                    runs.append(Run(task, GUIDED, steps, seed))
        for task in dict.fromkeys(r.task for r in runs):
            record(task)

        def job(run: Run) -> None:
            train(run)
            evaluate(run, args.episodes)
            if run.seed == args.seeds[0]:
                axis_runs(run, args.episodes, args.sampler_axis, args.guidance_axis)

        with ThreadPoolExecutor(args.jobs) as pool:
            for f in [pool.submit(job, r) for r in runs]:
                f.result()

    if args.no_report:
        return 0
    from benchmarking.report import report

    report(
        WORK,
        args.out,
        args.chunks,
        command="python scripts/benchmark.py " + " ".join(sys.argv[1:] if argv is None else argv),
        machine={"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()},
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
