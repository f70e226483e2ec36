"""Few-step distillation: a student that lands where the teacher's deterministic DDIM path ends, in 1–2 calls.

The teacher's DDIM sampler with η = 0 is a deterministic map Φ: x_T ↦ x_0 (the discretised probability-flow
ODE, Song et al. 2021). It pushes the noise N(0, I) forward onto the teacher's action distribution, so a
network that reproduces Φ — not its average over x_T — reproduces that distribution, both modes included:
each x_T already decides which route its chunk takes. The student is trained on the teacher's own pairs
(Luhman & Luhman 2021, "knowledge distillation" of a sampler), drawn fresh at every step:

    x_T ~ N(0, I),   x_0* = Φ_teacher(x_T, c)                    (teacher DDIM-n, n = distill_teacher_steps, 5)
    one call:   x̂_0¹ = f_θ(x_T, T-1, c)                                   (the student's 1-step DDIM)
    two calls:  x_m  = DDIM step T-1 → m from (x_T, sg[x̂_0¹])            (m = the middle of the 2-step trailing grid)
                x̂_0² = f_θ(x_m, m, c)
    L = ½ (||x̂_0¹ - x_0*||² + ||x̂_0² - x_0*||²)

sg is stop-gradient: the second call learns from the very x_m the 2-step sampler will hand it at run time,
so training and sampling see the same inputs (no train/test gap between the teacher's x_m and the
student's). The student predicts x_0 directly ("sample" prediction), the only target that is well posed at
ᾱ_{T-1} ≈ 0 (ε-prediction at one step gives x̂_0 = (x_T - sqrt(1 - ᾱ) ε̂) / sqrt(ᾱ), a 0/0), and starts from
the teacher's EMA weights.

Why this and not the alternatives, for chunks of 16 × 2–4 numbers on a CPU:
* Consistency distillation (Song et al. 2023; Consistency Policy, Prasad et al. 2024) bootstraps from the
  student's own earlier targets along a one-step teacher ODE solve; it trades exactness of the target for
  not running the teacher's whole path, and scored 0.672 against its teacher's 0.829 at one step.
  Here the whole teacher path is cheap (n calls of a 1 M-parameter MLP on a batch), so the target can be
  the exact end point, and there is no bootstrapping error to accumulate.
* Distribution matching (OneDP, Wang et al. 2025) needs a second "fake score" network trained alongside;
  it keeps modes by construction of a KL, at twice the networks and a less stable objective.
* Progressive distillation (Salimans & Ho 2022) reaches 1 step through log₂ n rounds of the same regression.
What regression cannot do is jump: where Φ switches route between neighbouring x_T, an under-fitted student
averages the two. The benchmark measures that directly (chunks "between" the ring's routes).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from lerobot_ddpm_head.samplers import ddim_step
from lerobot_ddpm_head.schedule import PredictionType, TimestepSpacing

if TYPE_CHECKING:
    from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig
    from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadModel

# Fields that must be the teacher's for its weights to initialise the student and its end points to be
# reachable by it: the network, the conditioning, the schedule, the chunk layout.
ARCHITECTURE_FIELDS = (
    "n_obs_steps", "horizon", "denoiser_type", "diffusion_step_embed_dim", "mlp_hidden_dim", "mlp_num_blocks",
    "down_dims", "kernel_size", "n_groups", "use_film_scale_modulation", "vision_backbone", "fast_cnn_channels",
    "resize_shape", "crop_shape", "use_group_norm", "spatial_softmax_num_keypoints",
    "use_separate_rgb_encoder_per_camera", "num_train_timesteps", "beta_schedule", "beta_start", "beta_end",
)  # fmt: skip


class TeacherError(ValueError):
    """The teacher checkpoint cannot be distilled (the message names the problem and the fix)."""


def read_teacher_config(path: str | Path) -> dict:
    """The teacher's saved config.json, refusing in one line a folder that is not a ddpm_head checkpoint with EMA."""
    folder = Path(path)
    config_file = folder / "config.json"
    if not config_file.is_file() or not (folder / "model.safetensors").is_file():
        raise TeacherError(
            f"teacher {folder} is not a checkpoint folder (config.json and model.safetensors); pass the "
            "pretrained_model folder lerobot-train wrote, e.g. outputs/train/<run>/checkpoints/last/pretrained_model."
        )
    saved = json.loads(config_file.read_text())
    if saved.get("type") != "ddpm_head":
        raise TeacherError(
            f"teacher {folder} is a {saved.get('type')!r} checkpoint; distillation needs a ddpm_head teacher "
            "(train one with lerobot-train --policy.type=ddpm_head)."
        )
    if saved.get("distill_teacher_path"):
        raise TeacherError(
            f"teacher {folder} is itself a distilled student (of {saved['distill_teacher_path']}); distil from "
            "the original teacher."
        )
    if not saved.get("use_ema", True):
        raise TeacherError(
            f"teacher {folder} was trained with use_ema=false; its raw weights are the noisy end of training: "
            "distil from a checkpoint trained with EMA (the default, use_ema=true)."
        )
    return saved


def check_student_matches(student: DdpmHeadConfig, saved_teacher: dict) -> None:
    """Refuse, in one line, a student config whose network or schedule is not the teacher's."""
    differ = []
    for name in ARCHITECTURE_FIELDS:
        if name not in saved_teacher:
            continue
        trained, asked = saved_teacher[name], getattr(student, name)
        if isinstance(asked, tuple):
            asked = list(asked)
        if trained != asked:
            differ.append(f"{name}={asked!r} (teacher: {trained!r})")
    if differ:
        raise TeacherError(
            f"the student's config differs from the teacher {student.distill_teacher_path} in {', '.join(differ)}; "
            "a student has the teacher's network: start it with ddpm-head-distill --teacher PATH, which copies them."
        )


def load_teacher(student_config: DdpmHeadConfig) -> DdpmHeadModel:
    """The teacher's EMA network, frozen, in eval mode, with its sampler set to deterministic DDIM-n."""
    from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

    path = student_config.distill_teacher_path
    read_teacher_config(path)
    teacher = DdpmHeadPolicy.from_pretrained(path)
    if teacher.ema_model is None or int(teacher.ema_step) == 0:
        raise TeacherError(
            f"teacher {path} has no trained EMA weights (ema_step=0); distil from a checkpoint trained with "
            "use_ema=true for at least one step."
        )
    model = teacher.ema_model
    model.config = copy.copy(teacher.config)  # its own sampler settings, not shared with the student's
    model.config.noise_scheduler_type = "DDIM"
    model.config.num_inference_steps = student_config.distill_teacher_steps
    model.config.timestep_spacing = "trailing"
    model.config.eta = 0.0
    return model.eval().requires_grad_(False)


def distillation_loss(
    student: DdpmHeadModel, teacher: DdpmHeadModel, batch: dict[str, Tensor], generator: torch.Generator | None
) -> tuple[Tensor, dict]:
    """L = ½ (||f_θ(x_T, T-1) - Φ(x_T)||² + ||f_θ(x_m, m) - Φ(x_T)||²) over K draws of x_T a sample (module docstring).

    batch: the normalised training batch (observation keys (B, n_obs_steps, ...)); returns the loss and logs.
    """
    cfg = student.config
    K = cfg.noise_samples_per_item
    batch = student.cast_inputs(batch)
    cond = student.encoder(batch, generator).repeat_interleave(K, dim=0)  # (B K, cond_dim), with augmentation
    with torch.no_grad():
        teacher_cond = teacher.encode(batch).repeat_interleave(K, dim=0)  # teacher in eval mode: no augmentation
        x_T = torch.randn(
            (teacher_cond.shape[0], cfg.horizon, student.action_dim), generator=generator, dtype=cond.dtype
        ).to(cond.device)  # (B K, horizon, A)
        target = teacher.sample(teacher_cond, noise=x_T)  # Φ(x_T): (B K, horizon, A)
    two = student.inference_schedule(2, TimestepSpacing.TRAILING.value)  # timesteps (m, T-1), cached
    clip = cfg.clip_sample_range if cfg.clip_sample else None
    t_first = two.timesteps[1].expand(x_T.shape[0])
    first = student.denoiser(x_T, t_first, cond)  # x̂_0 after one call
    x_mid = ddim_step(two, 1, x_T, first.detach(), None, prediction_type=PredictionType.SAMPLE, clip_sample_range=clip)
    second = student.denoiser(x_mid, two.timesteps[0].expand(x_T.shape[0]), cond)  # x̂_0 after two calls
    loss_one = F.mse_loss(first.float(), target.float())
    loss_two = F.mse_loss(second.float(), target.float())
    loss = 0.5 * (loss_one + loss_two)
    info = {"distill_1step_mse": float(loss_one.detach()), "distill_2step_mse": float(loss_two.detach())}
    return loss, info
