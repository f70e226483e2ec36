"""`ddpm-head-distill --teacher PATH`: lerobot-train, set up to distil a ddpm_head checkpoint into a 1–2 step student.

    ddpm-head-distill --teacher outputs/train/ring/checkpoints/last/pretrained_model --steps 300 \\
        --output_dir=outputs/train/ring_student

It runs LeRobot's own `lerobot-train` in this process (dataset, processors, optimiser, checkpointing,
progress, logging, Hub push all LeRobot's), from the teacher's saved `train_config.json` (same dataset,
env, batch size, and the teacher's network, which the student must share), with these changes to the
policy: `distill_teacher_path` (which makes the loss the distillation loss, `distillation.py`), x_0
prediction, DDIM with trailing spacing and η = 0, one inference step (two also work), no guidance and
no condition dropout, 8 noise draws per loaded sample, and the teacher's peak learning rate. Every other
`lerobot-train` flag is passed through and wins over these (`--seed`, `--batch_size`, `--dataset.root`,
`--policy.push_to_hub` ...). The command
it runs is printed first, so the same run is one `lerobot-train` line too. Resume an interrupted
distillation as any LeRobot run:

    lerobot-train --config_path=<output_dir>/checkpoints/last/pretrained_model/train_config.json --resume=true

Why a command of its own and not only `lerobot-train --policy.distill_teacher_path=...`: a student must have
the teacher's network, schedule and chunk layout, about twenty fields a user would otherwise have to
repeat by hand; this reads them from the teacher and checks the teacher before anything is built.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lerobot_ddpm_head.distillation import TeacherError, read_teacher_config

# The teacher's own peak rate, warmed up over the first tenth (on the ring, 3e-4 left more chunks between
# the routes after the same steps, 3e-3 did no better than 1e-3).
STUDENT_LR = 1e-3
# Noise draws x_T per loaded sample, each one (x_T, Φ(x_T)) pair: 8 with the teacher's DDIM-5 cost what 4 did
# with DDIM-10 (16 did not help on the ring: docs/distillation.md).
STUDENT_NOISE_SAMPLES = 8
DEFAULT_STEPS_FRACTION = 0.2  # of the teacher's training steps, when --steps is not given


def _default(name: str):
    """A DdpmHeadConfig field's default: the teacher's saved config holds every field, the distillation ones
    included (at their values when it was trained), so the student's must be given explicitly."""
    from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig

    return DdpmHeadConfig.__dataclass_fields__[name].default


def student_flags(teacher: str | Path, steps: int | None = None) -> list[str]:
    """The `lerobot-train` arguments that distil `teacher` (a pretrained_model folder) for `steps` steps.

    Raises TeacherError (one line) for a folder that is not a ddpm_head checkpoint with EMA, or steps < 1.
    """
    folder = Path(teacher).resolve()
    saved = read_teacher_config(folder)
    train_config = folder / "train_config.json"
    if not train_config.is_file():
        raise TeacherError(
            f"teacher {folder} has no train_config.json (lerobot-train saves one in every checkpoint's "
            "pretrained_model folder); pass that folder, or run lerobot-train --policy.distill_teacher_path=... yourself."
        )
    trained = json.loads(train_config.read_text())
    if steps is None:
        steps = max(1, round(DEFAULT_STEPS_FRACTION * int(trained.get("steps") or 0)))
    if not isinstance(steps, int) or steps < 1:
        raise TeacherError(f"--steps={steps!r} must be a positive number of distillation steps, e.g. --steps=300.")
    job = trained.get("job_name") or saved.get("type", "ddpm_head")
    return [
        f"--config_path={train_config}",
        f"--policy.distill_teacher_path={folder}",
        f"--policy.distill_teacher_steps={_default('distill_teacher_steps')}",
        "--policy.distill_train_steps=0",
        "--policy.prediction_type=sample",
        "--policy.noise_scheduler_type=DDIM",
        "--policy.timestep_spacing=trailing",
        "--policy.eta=0.0",
        "--policy.num_inference_steps=1",
        "--policy.guidance_scale=1.0",
        "--policy.condition_dropout_prob=0.0",
        f"--policy.optimizer_lr={STUDENT_LR}",
        f"--policy.noise_samples_per_item={STUDENT_NOISE_SAMPLES}",
        f"--policy.scheduler_warmup_steps={max(1, steps // 10)}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--job_name={job}_student",
        "--output_dir=null",  # not the teacher's: lerobot-train's outputs/train/<date>/<time>_<job>, unless given
        "--resume=false",
    ]


def _merge(ours: list[str], theirs: list[str]) -> list[str]:
    """`ours` with every flag the user also gave dropped, then the user's: theirs win, each flag appears once."""
    given = {a.split("=", 1)[0] for a in theirs if a.startswith("--")}
    return [a for a in ours if a.split("=", 1)[0] not in given] + theirs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="ddpm-head-distill",
        description=__doc__.split("\n\n")[0],
        epilog="Any other argument is a lerobot-train flag, passed through (e.g. --output_dir=..., --seed=...).",
    )
    parser.add_argument(
        "--teacher", required=True, help="the teacher's pretrained_model folder (a lerobot-train checkpoint)"
    )
    parser.add_argument("--steps", type=int, default=None, help="distillation steps (default: 20 %% of the teacher's)")
    args, passthrough = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    try:
        ours = student_flags(args.teacher, args.steps)
    except TeacherError as e:
        parser.exit(2, f"ddpm-head-distill: error: {e}\n")
    flags = _merge(ours, passthrough)
    print("lerobot-train " + " ".join(flags), flush=True)
    from lerobot.scripts.lerobot_train import main as lerobot_train

    saved_argv = sys.argv
    sys.argv = ["lerobot-train", *flags]
    try:
        lerobot_train()
    finally:
        sys.argv = saved_argv
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
