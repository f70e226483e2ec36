"""`DdpmHeadConfig`: the draccus config of the ``ddpm_head`` policy type.

Where a field means what a field of LeRobot's ``diffusion`` config means, it has the same name and
meaning (``horizon``, ``n_obs_steps``, ``n_action_steps``, ``num_train_timesteps``, ``num_inference_steps``,
``noise_scheduler_type``, ``beta_schedule``, ``prediction_type``, ``clip_sample``, ``down_dims``, vision
fields ...), so switching ``--policy.type=diffusion`` to ``--policy.type=ddpm_head`` keeps the rest of a
command line valid. The defaults differ where a CPU control loop needs it: a small MLP denoiser sampled
with 10 DDIM steps, and a short horizon; and the network predicts x_0 (``prediction_type="sample"``), which
trained far better than ε with that MLP.

Every check raises ``ValueError`` naming the field, the offending value and what would do.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

from lerobot_ddpm_head.samplers import DdpmVariance
from lerobot_ddpm_head.schedule import BetaSchedule, PredictionType, TimestepSpacing

NOISE_SCHEDULER_TYPES = ("DDPM", "DDIM")
DENOISER_TYPES = ("mlp", "unet")
GUIDANCE_CONDITIONS = ("observation", "goal")

logger = logging.getLogger(__name__)


@PreTrainedConfig.register_subclass("ddpm_head")
@dataclass
class DdpmHeadConfig(PreTrainedConfig):
    """Configuration of :class:`~lerobot_ddpm_head.modeling_ddpm_head.DdpmHeadPolicy`.

    Inputs: ``observation.state`` and/or ``observation.environment_state`` and/or ``observation.image*``
    (at least one); output: ``action``. The policy sees ``n_obs_steps`` observations and generates a chunk
    of ``horizon`` actions starting at the oldest of them, of which ``n_action_steps`` (from the current
    step on) are executed before it plans again (receding horizon). So ``n_action_steps <= horizon -
    n_obs_steps + 1``.

    Diffusion: a ``beta_schedule`` of ``num_train_timesteps`` steps; the denoiser predicts
    ``prediction_type`` ("epsilon", "sample" or "v_prediction"); sampling uses ``noise_scheduler_type``
    ("DDPM" ancestral or "DDIM" with ``eta``) over ``num_inference_steps`` steps picked by
    ``timestep_spacing``. All sampler fields can be changed on a trained checkpoint
    (``lerobot-eval --policy.path=... --policy.num_inference_steps=5``).

    Classifier-free guidance: in training the condition named by ``guidance_condition`` (the whole
    ``observation``, or only the ``goal`` = ``observation.environment_state``) is replaced by a learned null
    embedding with probability ``condition_dropout_prob``; at sampling the network output f (ε, x_0 or v,
    whichever ``prediction_type`` says) is guided as f = f_∅ + s (f_c - f_∅) with s = ``guidance_scale``
    (s = 1: plain conditional sampling, one network call per step). At a fixed x_t each of ε, x_0 and v is
    an affine function of the others, so guiding any one of them guides the other two the same way.
    ``guidance_condition`` and ``condition_dropout_prob`` are training-time properties: loading a
    checkpoint refuses a ``guidance_condition`` other than the trained one, and a ``guidance_scale`` != 1 on
    a checkpoint trained without condition dropout (``validation.check_trained_fields``).

    ``drop_n_last_frames`` (read by LeRobot's ``EpisodeAwareSampler``): None means
    horizon - n_action_steps - n_obs_steps + 1 (at least 0), filled in at construction, so the saved config
    holds the number; an explicit value is kept.
    """

    # ---------------------------------------------------------------- inputs / output structure
    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MIN_MAX,
            "ENV": NormalizationMode.MIN_MAX,
            # MIN_MAX maps actions to [-1, 1], so that `clip_sample` with range 1 means "stay in the data's range".
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    # The last frames of an episode would mostly see copy-padded action chunks (LeRobot's sampler drops them).
    # None: horizon - n_action_steps - n_obs_steps + 1 (7 with the defaults), set in __post_init__.
    drop_n_last_frames: int | None = None

    # ---------------------------------------------------------------- vision (same names as `diffusion`)
    # The image trunk: "fast_cnn" (four 3x3 convolutions, `fast_cnn_channels`, GroupNorm: about 20x cheaper
    # to train on a CPU than ResNet-18) or a torchvision "resnet*" (LeRobot diffusion's default, "resnet18").
    # State-only policies build no image encoder, whatever this says.
    vision_backbone: str = "fast_cnn"
    fast_cnn_channels: tuple[int, ...] = (32, 32, 64, 64)
    # A local file with a torchvision state dict (e.g. resnet18-f37072fd.pth), or None for random init.
    pretrained_backbone_weights: str | None = None
    resize_shape: tuple[int, int] | None = None
    crop_shape: tuple[int, int] | None = None
    crop_is_random: bool = True
    use_group_norm: bool = True
    spatial_softmax_num_keypoints: int = 32
    use_separate_rgb_encoder_per_camera: bool = False
    # DrQ's random shift, training only: pad each image by this many pixels (replicating the border) and crop
    # it back at a random offset per sample (after resize_shape/crop_shape). Off by default: with a fixed
    # camera the image's coordinates are the world's, and a shift of a few pixels moves the goal against the
    # robot's own (unshifted) position in `observation.state` -- PointMaze_Medium from pixels: 62 % with a
    # 4-pixel shift, 96 % without (docs/configs_results.md). Turn it on for cameras that move.
    random_shift_pad: int = 0

    # ---------------------------------------------------------------- denoiser network
    # "mlp": a FiLM-conditioned residual MLP over the flattened chunk (fast on CPU);
    # "unet": Diffusion Policy's FiLM-conditioned temporal-convolution U-Net.
    denoiser_type: str = "mlp"
    diffusion_step_embed_dim: int = 128
    mlp_hidden_dim: int = 256
    mlp_num_blocks: int = 3
    down_dims: tuple[int, ...] = (64, 128, 256)
    kernel_size: int = 5
    n_groups: int = 8
    use_film_scale_modulation: bool = True

    # ---------------------------------------------------------------- noise schedule and samplers
    noise_scheduler_type: str = "DDIM"
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    beta_start: float = 0.0001
    beta_end: float = 0.02
    # What the network outputs. "sample" (x_0) by default: with the MLP head on Fetch Push/PickAndPlace demos,
    # same data, budget and sampler, x_0-prediction reached 78-96 % success where "epsilon" (the DDPM paper's
    # and LeRobot diffusion's choice) and "v_prediction" stayed at 16-32 % (docs/configs_results.md).
    prediction_type: str = "sample"
    clip_sample: bool = True
    clip_sample_range: float = 1.0
    # None: every training timestep (LeRobot's convention).
    num_inference_steps: int | None = 10
    # "trailing" always starts sampling at the noisiest step, which matters with few steps (Lin et al. 2024).
    timestep_spacing: str = "trailing"
    eta: float = 0.0  # DDIM only: 0 deterministic, 1 ≈ DDPM
    ddpm_variance: str = "posterior"  # DDPM only: "posterior" (β̃_t) or "beta" (β_t)

    # ---------------------------------------------------------------- classifier-free guidance
    condition_dropout_prob: float = 0.0
    guidance_scale: float = 1.0
    guidance_condition: str = "observation"

    # ---------------------------------------------------------------- EMA of the weights
    use_ema: bool = True
    ema_decay: float = 0.999  # reached after warm-up: decay_k = min(ema_decay, (1 + k) / (10 + k))

    # ---------------------------------------------------------------- loss
    do_mask_loss_for_padding: bool = False
    # (t, ε) draws per loaded sample and step: more diffusion training per sample at the cost of network
    # time only. On a CPU, LeRobot's dataset loading (~3-7 ms a sample) dominates a step of the MLP head.
    noise_samples_per_item: int = 4

    # ---------------------------------------------------------------- few-step distillation
    # A trained ddpm_head checkpoint (its pretrained_model folder) this policy is distilled from: set, the
    # training loss teaches this network to map x_T to the end point of the teacher's deterministic DDIM path
    # in one call, and in two (``distillation.py``). Kept in the saved config as the student's provenance;
    # the teacher is read only while training. `ddpm-head-distill --teacher PATH` fills in the rest.
    distill_teacher_path: str | None = None
    # DDIM steps of the teacher's sampler whose end points the student learns. 5: from the ring's start the
    # teacher's DDIM-5 splits its chunks between the routes as DDIM-10 does, with none between them (DDIM-1:
    # 16 % between), at half the teacher's cost per distillation step.
    distill_teacher_steps: int = 5
    # Optimiser steps of distillation so far, counted by the policy and saved with each checkpoint.
    distill_train_steps: int = 0

    # ---------------------------------------------------------------- training presets
    optimizer_lr: float = 1e-3
    optimizer_betas: tuple[float, float] = (0.95, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 1e-6
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 200
    scheduler_decay_steps: int = 100_000  # shrunk to the run's --steps by LeRobot when shorter
    scheduler_decay_lr: float = 1e-5

    def __post_init__(self) -> None:
        super().__post_init__()
        try:
            self._validate_fields()
            if self.drop_n_last_frames is None:
                self.drop_n_last_frames = max(self.horizon - self.n_action_steps - self.n_obs_steps + 1, 0)
        except ValueError as e:
            # On the command line draccus replaces this message by "Couldn't instantiate class DdpmHeadConfig
            # using the given arguments"; say it on stderr first so that the user sees the field and the fix.
            logger.error("ddpm_head config error: %s", e)
            raise

    # ---------------------------------------------------------------- validation
    def _validate_fields(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}`={value!r} must be a positive integer.")

        for name in (
            "n_obs_steps",
            "horizon",
            "n_action_steps",
            "num_train_timesteps",
            "noise_samples_per_item",
            "n_groups",
            "mlp_hidden_dim",
            "mlp_num_blocks",
            "diffusion_step_embed_dim",
            "kernel_size",
        ):
            positive(name)
        for name in ("eta", "beta_start", "beta_end", "clip_sample_range", "guidance_scale", "ema_decay"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"`{name}`={value!r} must be a finite number.")
        if self.kernel_size % 2 == 0:
            raise ValueError(
                f"`kernel_size`={self.kernel_size} must be odd, so that the U-Net's same-padding convolutions keep "
                f"the chunk length (e.g. {self.kernel_size - 1} or {self.kernel_size + 1})."
            )
        BetaSchedule.parse(self.beta_schedule)
        PredictionType.parse(self.prediction_type)
        TimestepSpacing.parse(self.timestep_spacing)
        DdpmVariance.parse(self.ddpm_variance)
        if self.noise_scheduler_type not in NOISE_SCHEDULER_TYPES:
            raise ValueError(
                f"`noise_scheduler_type`={self.noise_scheduler_type!r} is not supported; use one of "
                f"{list(NOISE_SCHEDULER_TYPES)} (upper case, as in LeRobot's diffusion policy)."
            )
        if self.denoiser_type not in DENOISER_TYPES:
            raise ValueError(
                f"`denoiser_type`={self.denoiser_type!r} is not supported; use one of {list(DENOISER_TYPES)}."
            )
        if self.guidance_condition not in GUIDANCE_CONDITIONS:
            raise ValueError(
                f"`guidance_condition`={self.guidance_condition!r} is not supported; use one of {list(GUIDANCE_CONDITIONS)}."
            )
        if self.num_inference_steps is not None and not 1 <= self.num_inference_steps <= self.num_train_timesteps:
            raise ValueError(
                f"`num_inference_steps`={self.num_inference_steps} must be between 1 and "
                f"`num_train_timesteps`={self.num_train_timesteps} (or None for all of them)."
            )
        if not 0.0 <= self.eta <= 1.0:
            raise ValueError(f"`eta`={self.eta} must lie in [0, 1] (0: deterministic DDIM, 1: DDPM-like noise).")
        if not 0 < self.beta_start < self.beta_end < 1:
            raise ValueError(
                f"`beta_start`={self.beta_start} and `beta_end`={self.beta_end} must satisfy 0 < beta_start < beta_end < 1."
            )
        if self.clip_sample and self.clip_sample_range <= 0:
            raise ValueError(f"`clip_sample_range`={self.clip_sample_range} must be > 0 (or set clip_sample=false).")
        if self.n_action_steps > self.horizon - self.n_obs_steps + 1:
            raise ValueError(
                f"`n_action_steps`={self.n_action_steps} is longer than what a chunk covers from the current step: "
                f"horizon - n_obs_steps + 1 = {self.horizon} - {self.n_obs_steps} + 1 = "
                f"{self.horizon - self.n_obs_steps + 1}; lower n_action_steps or raise horizon."
            )
        if self.denoiser_type == "unet":
            if len(self.down_dims) == 0:
                raise ValueError("`down_dims` must name at least one U-Net stage, e.g. [64,128,256].")
            factor = 2 ** (len(self.down_dims) - 1)
            if self.horizon % factor != 0:
                raise ValueError(
                    f"`horizon`={self.horizon} cannot be downsampled by the U-Net: with down_dims={list(self.down_dims)} "
                    f"it halves the chunk {len(self.down_dims) - 1} times, so horizon must be a multiple of {factor} "
                    f"(e.g. {max(factor, (self.horizon // factor) * factor)} or {(self.horizon // factor + 1) * factor})."
                )
            bad = [d for d in self.down_dims if d % self.n_groups != 0]
            if bad:
                raise ValueError(
                    f"`down_dims`={list(self.down_dims)}: {bad} not divisible by `n_groups`={self.n_groups}."
                )
        if not 0.0 <= self.condition_dropout_prob < 1.0:
            raise ValueError(f"`condition_dropout_prob`={self.condition_dropout_prob} must lie in [0, 1).")
        if self.guidance_scale != 1.0 and self.condition_dropout_prob == 0.0:
            raise ValueError(
                f"`guidance_scale`={self.guidance_scale} needs an unconditional model, but "
                "`condition_dropout_prob`=0 never trains one; train with e.g. --policy.condition_dropout_prob=0.1, "
                "or keep guidance_scale=1."
            )
        if self.guidance_scale < 0:
            raise ValueError(f"`guidance_scale`={self.guidance_scale} must be >= 0 (1 = no guidance).")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"`ema_decay`={self.ema_decay} must lie in [0, 1).")
        if not isinstance(self.vision_backbone, str) or not (
            self.vision_backbone == "fast_cnn" or self.vision_backbone.startswith("resnet")
        ):
            raise ValueError(
                f"`vision_backbone`={self.vision_backbone!r} must be 'fast_cnn' or a torchvision ResNet, e.g. 'resnet18'."
            )
        if self.vision_backbone == "fast_cnn" and self.pretrained_backbone_weights is not None:
            raise ValueError(
                f"`pretrained_backbone_weights`={self.pretrained_backbone_weights!r} needs a torchvision ResNet, but "
                "`vision_backbone`='fast_cnn' is always trained from scratch; add --policy.vision_backbone=resnet18 "
                "(or drop pretrained_backbone_weights)."
            )
        if len(self.fast_cnn_channels) == 0 or any(not isinstance(c, int) or c < 1 for c in self.fast_cnn_channels):
            raise ValueError(
                f"`fast_cnn_channels`={list(self.fast_cnn_channels)} must be one or more positive integers, e.g. [32,32,64,64]."
            )
        if not isinstance(self.random_shift_pad, int) or self.random_shift_pad < 0:
            raise ValueError(f"`random_shift_pad`={self.random_shift_pad!r} must be an integer >= 0 (0: no shift).")
        if self.drop_n_last_frames is not None and (
            not isinstance(self.drop_n_last_frames, int) or self.drop_n_last_frames < 0
        ):
            raise ValueError(
                f"`drop_n_last_frames`={self.drop_n_last_frames!r} must be an integer >= 0, or null for "
                "horizon - n_action_steps - n_obs_steps + 1."
            )
        if self.pretrained_backbone_weights is not None and self.use_group_norm:
            raise ValueError(
                f"`pretrained_backbone_weights`={self.pretrained_backbone_weights!r} with `use_group_norm`=True would "
                "replace the loaded BatchNorm layers by freshly initialised GroupNorm; add --policy.use_group_norm=false "
                "to keep the pretrained weights (or drop pretrained_backbone_weights)."
            )
        if self.distill_teacher_path is not None:
            self._validate_student()
        for name in ("resize_shape", "crop_shape"):
            shape = getattr(self, name)
            if shape is not None and (len(shape) != 2 or any(int(d) <= 0 for d in shape)):
                raise ValueError(f"`{name}`={shape} must be a pair of positive integers (H, W) or None.")

    # Sampler settings a distilled student is made for; anything else is refused in one line. The student learns
    # the teacher's end points from x_T (one call) and from its own first DDIM step (two calls), conditionally:
    # guidance, if the teacher used it, is inside those end points.
    STUDENT_SAMPLER = {
        "noise_scheduler_type": "DDIM",
        "timestep_spacing": "trailing",
        "eta": 0.0,
        "prediction_type": "sample",
        "guidance_scale": 1.0,
        "condition_dropout_prob": 0.0,
    }
    STUDENT_STEPS = (1, 2)

    def _validate_student(self) -> None:
        if not isinstance(self.distill_teacher_steps, int) or self.distill_teacher_steps < 1:
            raise ValueError(f"`distill_teacher_steps`={self.distill_teacher_steps!r} must be a positive integer.")
        if not self.distill_teacher_steps <= self.num_train_timesteps:
            raise ValueError(
                f"`distill_teacher_steps`={self.distill_teacher_steps} must be at most `num_train_timesteps`="
                f"{self.num_train_timesteps}."
            )
        if self.num_inference_steps not in self.STUDENT_STEPS:
            raise ValueError(
                f"`num_inference_steps`={self.num_inference_steps}: this policy is a student distilled from "
                f"{self.distill_teacher_path} for 1 or 2 DDIM steps; use --policy.num_inference_steps=1 (or 2), or "
                "evaluate the teacher for more steps."
            )
        for name, value in self.STUDENT_SAMPLER.items():
            if getattr(self, name) != value:
                raise ValueError(
                    f"`{name}`={getattr(self, name)!r}: this policy is a student distilled from "
                    f"{self.distill_teacher_path}, made for {name}={value!r} only; drop the override (use the "
                    "teacher for other samplers)."
                )

    @property
    def is_distilled_student(self) -> bool:
        return self.distill_teacher_path is not None

    def validate_features(self) -> None:
        """Checks that need the dataset's features (called by the policy, after LeRobot fills them in)."""
        if self.action_feature is None:
            raise ValueError(
                "ddpm_head needs an 'action' output feature, and none was found; the dataset must have an 'action' column."
            )
        has_obs = self.robot_state_feature or self.env_state_feature or self.image_features
        if not has_obs:
            raise ValueError(
                "ddpm_head needs at least one observation feature ('observation.state', "
                "'observation.environment_state' or 'observation.image*'), and the input features "
                f"{sorted(self.input_features or {})} have none."
            )
        if self.guidance_condition == "goal" and self.condition_dropout_prob > 0 and self.env_state_feature is None:
            raise ValueError(
                "`guidance_condition`='goal' drops 'observation.environment_state', which this dataset lacks; "
                "use --policy.guidance_condition=observation."
            )
        if self.image_features:
            shapes = {key: tuple(ft.shape) for key, ft in self.image_features.items()}
            first_key, first = next(iter(shapes.items()))
            for key, shape in shapes.items():
                if shape != first and self.resize_shape is None:
                    raise ValueError(
                        f"images of unequal size: `{key}` is {shape} but `{first_key}` is {first}; "
                        "set --policy.resize_shape='[H,W]' to bring them to one size."
                    )
            if self.crop_shape is not None:
                h, w = self.resize_shape if self.resize_shape is not None else first[1:]
                if self.crop_shape[0] > h or self.crop_shape[1] > w:
                    raise ValueError(
                        f"`crop_shape`={list(self.crop_shape)} does not fit in images of size ({h}, {w}); "
                        "use a smaller crop or none."
                    )

    # ---------------------------------------------------------------- LeRobot's hooks
    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
        )

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None

    @property
    def effective_num_inference_steps(self) -> int:
        return self.num_train_timesteps if self.num_inference_steps is None else self.num_inference_steps
