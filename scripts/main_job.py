"""The main job: record demonstrations -> train ddpm_head with lerobot-train -> evaluate with lerobot-eval.

Run it through `bash scripts/main.sh` (which sets up the venv first). Every step is a real console command
(`ddpm-head-record`, `lerobot-train`, `lerobot-eval`), printed before it runs, so the same can be done by hand.

    python scripts/main_job.py                        # the default task: the two-route ring maze
    python scripts/main_job.py --task FetchReach-v4   # any config in configs/
    python scripts/main_job.py --steps 500 --episodes 20 --eval-episodes 10   # a quicker look

Nothing the user already has is overwritten: a dataset already in data/<task> is reused, and each run
writes into a new outputs/main/<task>-<time> folder.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent

# the ready tasks: one lerobot-train config each, configs/<task>.json, naming its dataset and env
TASKS = sorted(p.stem for p in (ROOT / "configs").glob("*.json"))
DEFAULT_TASK = "PointMaze_Ring-v3"
# Demonstrations each config was tuned with (successful expert episodes; README's table).
DEMOS = {"FetchPush-v4": 200, "FetchPickAndPlace-v4": 200, "FetchPush-v4-pixels": 800, "FetchReach-v4-pixels": 300}
# Recorder flags a config was tuned with beyond what its env observes: Reach from its cameras learns from
# DART demonstrations (the expert arrives in ~5 of 50 steps, so clean demonstrations hold few frames that
# show how the goal's position sets the action).
# Every camera config stores its frames losslessly: LeRobot's AV1 at CRF 30 moves the 3-pixel markers that carry
# the goal, and a policy trained on those frames is evaluated on the renders.
LOSSLESS = ["--video-codec", "lossless"]
RECORD_EXTRA = {
    "PointMaze_Ring-v3-pixels": LOSSLESS,
    "PointMaze_Medium-v3-pixels": LOSSLESS,
    "FetchPush-v4-pixels": LOSSLESS,
    "FetchReach-v4-pixels": [*LOSSLESS, "--action-noise", "0.5", "--record-clean-actions"],
}
DEFAULT_DEMOS = 100
STEP_LINE = re.compile(r"step:(\d+\S*) .*?loss:([0-9.eE+-]+)")
# what the training loss is the MSE of, by `prediction_type`
TARGET_NAMES = {"sample": "x₀", "epsilon": "ε", "v_prediction": "v"}


def _human_steps(s: str) -> float:
    """LeRobot's rounded step label ("800", "2K", "1M") as a number."""
    mult = {"K": 1_000, "M": 1_000_000}
    return float(s[:-1]) * mult[s[-1]] if s[-1] in mult else float(s)


def record_flags(env: dict) -> list[str]:
    """The recorder's flags for what a config's env observes: the observation type, camera size and views."""
    obs_type = env.get("obs_type", "state")
    if obs_type == "state":
        return []
    flags = ["--obs-type", obs_type]
    flags += ["--height", str(env.get("observation_height", 96)), "--width", str(env.get("observation_width", 96))]
    if env.get("cameras"):
        flags += ["--cameras", ",".join(env["cameras"])]
    return flags


def eval_env_flags(env: dict) -> list[str]:
    """lerobot-eval's --env.<field> flags for what a config's env observes (beyond its type and task)."""
    flags = []
    for key, value in env.items():
        if key in ("type", "task"):
            continue
        flags.append(f"--env.{key}=[{','.join(value)}]" if isinstance(value, list) else f"--env.{key}={value}")
    return flags


def banner(text: str) -> None:
    print(f"\n\033[1m==> {text}\033[0m", flush=True)


class _UpstreamNoise:
    """Keeps harmless upstream notices off the console (the log file keeps them):

    * LeRobot's multi-line "Could not load libtorchcodec ... Falling back to 'pyav'" warning, which appears only
      where FFmpeg's libraries are missing and the bootstrap could not install them (video decoding then uses
      PyAV, which works);
    * gymnasium-robotics' import-time note that the Adroit *Dense* rewards changed in 1.2.1 (no task here uses them);
    * and the `datasets` library's "Map:" progress lines.
    """

    ADROIT_NOTE = "AdroitHandRelocateDense-v1, AdroitHandHammerDense-v1, AdroitHandDoorDense-v1 environment's reward"

    def __init__(self):
        self.inside = False

    def show(self, line: str) -> bool:
        if "Could not load libtorchcodec" in line:
            self.inside = True
        if self.inside:
            self.inside = "Falling back to 'pyav'" not in line
            return False
        return not (line.startswith("Map:") or line.startswith(self.ADROIT_NOTE))


class _Stream:
    """Where a child's output goes: a terminal redraws progress bars in place; a pipe or a file gets a line now
    and then.

    tqdm redraws its bar by writing "\\r" and the new state. On a terminal every piece is passed through as it
    came. Elsewhere (a log file, `| tee`, CI) a redraw becomes a line only when `every` seconds have passed since
    the last one, and a bar's final state (the piece that ends with a newline) always does.
    """

    def __init__(self, out, tty: bool, every: float = 30.0):
        self.out, self.tty, self.every = out, tty, every
        self.last = -float("inf")

    def write(self, piece: str, end: str) -> None:
        if self.tty:
            self.out.write(piece + end)
        elif end == "\r":
            now = time.monotonic()
            if piece.strip() and now - self.last >= self.every:
                self.out.write(piece + "\n")
                self.last = now
        else:
            self.out.write(piece + "\n")
        self.out.flush()


def _pieces(stream) -> Iterator[tuple[str, str]]:
    """(text, terminator) pieces of a byte stream, split at "\\n", "\\r\\n" and "\\r", as they arrive."""
    import codecs

    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    buf = ""
    while chunk := stream.read1(65536):
        buf += decoder.decode(chunk)
        while (m := re.search(r"\r\n|\r|\n", buf)) is not None:
            if m.group() == "\r" and m.end() == len(buf):
                break  # a "\\r" at the end may be the first half of "\\r\\n"
            yield buf[: m.start()], "\n" if m.group() == "\r\n" else m.group()
            buf = buf[m.end() :]
    buf += decoder.decode(b"", final=True)
    if buf.rstrip("\r"):
        yield buf.rstrip("\r"), "\n"


def run(cmd: list[str], log: Path | None = None) -> str:
    """Run a command with its output streaming to the console (and to `log`); fail loudly. Returns its lines."""
    print("$ " + " ".join(shlex.quote(c) for c in cmd), flush=True)
    out_lines: list[str] = []
    quiet = _UpstreamNoise()
    console = _Stream(sys.stdout, tty=sys.stdout.isatty())
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT) as proc:
        with open(log or os.devnull, "w") as logf:
            logged = _Stream(logf, tty=False)
            for piece, end in _pieces(proc.stdout):
                if quiet.show(piece):
                    console.write(piece, end)
                logged.write(piece, end)
                if end == "\n":
                    out_lines.append(piece + "\n")
        rc = proc.wait()
    if rc != 0:
        tail = "".join(out_lines[-30:])
        sys.exit(f"\nmain job: `{Path(cmd[0]).name}` failed with exit code {rc}. Its last lines:\n{tail}")
    return "".join(out_lines)


def training_curve(log_text: str, log_freq: int) -> tuple[list[int], list[float]]:
    """(steps, losses) from lerobot-train's log lines.

    LeRobot prints the step rounded ("step:2K" for every step from 1500 to 2499), but it logs exactly when
    step % log_freq == 0, so the k-th logged line is step k · log_freq. The rounded labels are checked against
    that (a resumed run, which starts counting later, falls back to the labels).
    """
    from lerobot.utils.utils import format_big_number  # how lerobot-train writes the step

    matches = list(STEP_LINE.finditer(log_text))
    labels = [m.group(1) for m in matches]
    exact = [k * log_freq for k in range(1, len(matches) + 1)]
    agrees = [format_big_number(e) for e in exact] == labels
    steps = exact if agrees else [int(_human_steps(lab)) for lab in labels]
    return steps, [float(m.group(2)) for m in matches]


def _default_prediction_type() -> str:
    from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig

    return DdpmHeadConfig.prediction_type


def plot_curve(log_text: str, log_freq: int, prediction_type: str, png: Path) -> Path | None:
    steps, losses = training_curve(log_text, log_freq)
    if not steps:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = TARGET_NAMES.get(prediction_type, prediction_type)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, losses, marker="o", markersize=3)
    ax.set(xlabel="training step", ylabel=f"MSE of the predicted {target}", yscale="log")
    ax.set_title(f"ddpm_head training loss ({prediction_type}-prediction)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    (png.with_suffix(".json")).write_text(
        json.dumps({"step": steps, "loss": losses, "prediction_type": prediction_type})
    )
    return png


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--task",
        default=DEFAULT_TASK,
        choices=TASKS,
        help=f"a config in configs/ (default: {DEFAULT_TASK}, the two-route ring maze)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        help=f"demonstrations to record (default: what the task's config was tuned with, {DEFAULT_DEMOS} or {DEMOS})",
    )
    p.add_argument("--steps", type=int, help="training steps (default: the config's)")
    p.add_argument("--eval-episodes", type=int, default=50, help="evaluation episodes (default 50)")
    p.add_argument("--data-root", type=Path, default=ROOT / "data", help="where datasets live (default ./data)")
    p.add_argument("--output-root", type=Path, default=ROOT / "outputs" / "main", help="where runs are written")
    args = p.parse_args(argv)
    if args.episodes is None:
        args.episodes = DEMOS.get(args.task, DEFAULT_DEMOS)

    os.environ.setdefault("MUJOCO_GL", "egl")
    # One torch thread per process: lerobot-train's DataLoader workers already fill the cores, and a 2-thread
    # OpenMP pool on an oversubscribed 2-core machine stalls at every barrier (measured: 13 ms vs >400 ms a step).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    config = ROOT / "configs" / f"{args.task}.json"
    cfg = json.loads(config.read_text())
    env_type, env_task = cfg["env"]["type"], cfg["env"]["task"]
    repo_id = cfg["dataset"]["repo_id"]
    data = args.data_root / repo_id.split("/")[-1]
    run_dir = args.output_root / f"{args.task}-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=False)
    t_start = time.perf_counter()
    timings = {}

    banner(f"1/3 record {args.episodes} expert demonstrations of {env_task} -> {data}")
    t0 = time.perf_counter()
    if (data / "meta" / "info.json").is_file():
        print(f"reusing the dataset already in {data} (delete it, or pass --data-root, to record anew)")
    else:
        run([str(BIN / "ddpm-head-record"), "--task", env_task, "--episodes", str(args.episodes),
             "--root", str(data), "--repo-id", repo_id, "--only-success", *record_flags(cfg["env"]),
             *RECORD_EXTRA.get(args.task, [])],
            log=run_dir / "record.log")  # fmt: skip
    timings["record"] = time.perf_counter() - t0

    banner(f"2/3 train ddpm_head with lerobot-train ({config.relative_to(ROOT)})")
    t0 = time.perf_counter()
    train_dir = run_dir / "train"
    train_cmd = [
        str(BIN / "lerobot-train"),
        f"--config_path={config}",
        f"--dataset.root={data}",
        f"--output_dir={train_dir}",
    ]
    if args.steps:
        train_cmd += [f"--steps={args.steps}", f"--save_freq={args.steps}"]
    train_log = run(train_cmd, log=run_dir / "train.log")
    timings["train"] = time.perf_counter() - t0
    ckpt = train_dir / "checkpoints" / "last" / "pretrained_model"
    prediction_type = cfg.get("policy", {}).get("prediction_type") or _default_prediction_type()
    curve = plot_curve(train_log, int(cfg.get("log_freq", 200)), prediction_type, run_dir / "training_curve.png")

    banner(f"3/3 evaluate with lerobot-eval over {args.eval_episodes} episodes")
    t0 = time.perf_counter()
    eval_dir = run_dir / "eval"
    env_flags = [f"--env.type={env_type}", f"--env.task={env_task}", *eval_env_flags(cfg["env"])]
    run([str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", *env_flags,
         f"--eval.n_episodes={args.eval_episodes}", f"--eval.batch_size={min(10, args.eval_episodes)}",
         "--policy.device=cpu", f"--output_dir={eval_dir}"], log=run_dir / "eval.log")  # fmt: skip
    timings["eval"] = time.perf_counter() - t0
    info = json.loads((eval_dir / "eval_info.json").read_text())
    overall = info["overall"]
    videos = overall.get("video_paths") or []

    summary = {
        "task": env_task,
        "success_rate": overall["pc_success"],
        "n_episodes": overall["n_episodes"],
        "checkpoint": str(ckpt),
        "eval_info": str(eval_dir / "eval_info.json"),
        "video": videos[0] if videos else None,
        "training_curve": str(curve) if curve else None,
        "minutes": {k: round(v / 60, 2) for k, v in timings.items()}
        | {"total": round((time.perf_counter() - t_start) / 60, 2)},
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    banner(f"ddpm_head on {env_task}: {overall['pc_success']:.1f}% success over {overall['n_episodes']} episodes")
    print(f"  checkpoint       {ckpt}")
    print(f"  evaluation video {summary['video']}")
    print(f"  training curve   {summary['training_curve']}  (log: {run_dir / 'train.log'})")
    print(f"  summary          {run_dir / 'summary.json'}")
    print(f"  minutes          {summary['minutes']}")
    print(
        "\nPublish it:     ddpm-head-push "
        + f"{ckpt} --repo-id <you>/ddpm_head_{repo_id.split('/')[-1]} --eval-info {eval_dir}"
    )
    print(f"Evaluate again: lerobot-eval --policy.path={ckpt} {shlex.join(env_flags)} --eval.n_episodes=50")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
