"""`DdpmHeadPolicy`: LeRobot's policy shell around a conditional diffusion model over action chunks.

Batch contract (after LeRobot's preprocessor has normalised it)::

    training (`forward`):
        "observation.state":             (B, n_obs_steps, state_dim)        optional
        "observation.environment_state": (B, n_obs_steps, env_dim)          optional
        "observation.image*":            (B, n_obs_steps, 3, H, W)          optional (one key a camera)
        "action":                        (B, horizon, action_dim)           in [-1, 1] (MIN_MAX)
        "action_is_pad":                 (B, horizon)                       bool
    `select_action` (one control step): the same observation keys without the n_obs_steps axis,
        e.g. "observation.state": (B, state_dim); returns one action (B, action_dim). The policy keeps the
        last n_obs_steps observations in its queues (the first one repeated after `reset`).
    `predict_action_chunk` (called directly, e.g. by LeRobot's asynchronous inference server): the batch
        carries its own history, (B, n_obs_steps, ...) per observation key, oldest first, and is used as
        given: the queues are neither read nor changed. A batch without the time axis ((B, state_dim)) is
        accepted only when n_obs_steps == 1; otherwise it is refused with the shape expected.
        Returns (B, n_action_steps, action_dim).

Floating-point inputs are cast to the parameters' dtype at the model boundary, so a policy moved to
bfloat16 accepts the float32 batches LeRobot's normaliser produces.

Only this module knows about batches, queues and normalisation; the maths lives in `schedule`,
`samplers` and `denoiser`.
"""

import copy
from collections import deque
from collections.abc import Callable

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from lerobot_ddpm_head import distillation, validation
from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig
from lerobot_ddpm_head.denoiser import ConditionalMlp, ConditionalUnet1d, prepare
from lerobot_ddpm_head.samplers import DdpmVariance, ddim_sample, ddpm_sample
from lerobot_ddpm_head.schedule import NoiseSchedule, PredictionType, TimestepSpacing


class ObservationEncoder(nn.Module):
    """Observation history -> one conditioning vector c: (B, n_obs_steps · per_step_dim).

    Per step the features are laid out [state | images | environment_state], so the goal part
    (environment_state) is a fixed slice of c: :attr:`goal_mask` marks it, for goal-only guidance.
    """

    def __init__(self, config: DdpmHeadConfig):
        super().__init__()
        self.state_key = OBS_STATE if config.robot_state_feature is not None else None
        self.env_key = OBS_ENV_STATE if config.env_state_feature is not None else None
        self.image_keys = list(config.image_features)
        self.n_obs_steps = config.n_obs_steps
        state_dim = config.robot_state_feature.shape[0] if self.state_key else 0
        env_dim = config.env_state_feature.shape[0] if self.env_key else 0
        self.rgb_encoders = nn.ModuleList()
        image_dim = 0
        if self.image_keys:
            from lerobot_ddpm_head.vision import RgbEncoder

            shape = tuple(next(iter(config.image_features.values())).shape)
            n_encoders = len(self.image_keys) if config.use_separate_rgb_encoder_per_camera else 1
            for _ in range(n_encoders):
                self.rgb_encoders.append(
                    RgbEncoder(
                        shape,
                        backbone=config.vision_backbone,
                        pretrained_backbone_weights=config.pretrained_backbone_weights,
                        resize_shape=config.resize_shape,
                        crop_shape=config.crop_shape,
                        crop_is_random=config.crop_is_random,
                        use_group_norm=config.use_group_norm,
                        num_keypoints=config.spatial_softmax_num_keypoints,
                        random_shift_pad=config.random_shift_pad,
                        fast_cnn_channels=tuple(config.fast_cnn_channels),
                    )
                )
            image_dim = self.rgb_encoders[0].feature_dim * len(self.image_keys)
        per_step = state_dim + image_dim + env_dim
        self.cond_dim = per_step * self.n_obs_steps
        step_mask = torch.zeros(per_step, dtype=torch.bool)
        step_mask[state_dim + image_dim :] = True
        self.register_buffer("goal_mask", step_mask.repeat(self.n_obs_steps), persistent=False)  # (cond_dim,)

    def forward(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """`generator` (CPU) drives the images' training augmentation; None: the global RNG."""
        parts = []
        if self.state_key:
            parts.append(batch[self.state_key])  # (B, S, Ds)
        if self.image_keys:
            parts.append(self.encode_images(batch, generator))  # (B, S, n_cameras · 2K)
        if self.env_key:
            parts.append(batch[self.env_key])  # (B, S, De)
        return torch.cat(parts, dim=-1).flatten(1)  # (B, S · per_step)

    def encode_images(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """Every camera's frames -> (B, S, n_cameras · 2K), cameras in `image_keys` order.

        One shared encoder sees all cameras (of one size) as one batch of B·S·n_cameras images; separate
        encoders (or cameras of unequal size, brought to `resize_shape` inside the encoder) run one by one.
        """
        images = [batch[key] for key in self.image_keys]  # each (B, S, C, H, W)
        B, S = images[0].shape[:2]
        if len(self.rgb_encoders) == 1 and len({tuple(x.shape) for x in images}) == 1:
            stacked = torch.stack(images, dim=2).flatten(0, 2)  # (B · S · n_cameras, C, H, W)
            return self.rgb_encoders[0](stacked, generator).view(B, S, -1)
        feats = []
        for k, x in enumerate(images):
            encoder = self.rgb_encoders[k if len(self.rgb_encoders) > 1 else 0]
            feats.append(encoder(x.flatten(0, 1), generator).view(B, S, -1))  # (B, S, 2K)
        return torch.cat(feats, dim=-1)


class DdpmHeadModel(nn.Module):
    """The denoiser f_θ(x_t, t, c) (an ε, x_0 or v predictor) with its observation encoder, learned null
    condition and noise schedule."""

    def __init__(self, config: DdpmHeadConfig):
        super().__init__()
        self.config = config
        self.action_dim = config.action_feature.shape[0]
        self.encoder = ObservationEncoder(config)
        cond_dim = self.encoder.cond_dim
        if config.denoiser_type == "unet":
            self.denoiser = ConditionalUnet1d(
                self.action_dim,
                cond_dim,
                down_dims=tuple(config.down_dims),
                kernel_size=config.kernel_size,
                n_groups=config.n_groups,
                diffusion_step_embed_dim=config.diffusion_step_embed_dim,
                film_scale=config.use_film_scale_modulation,
            )
        else:
            self.denoiser = ConditionalMlp(
                self.action_dim,
                config.horizon,
                cond_dim,
                hidden_dim=config.mlp_hidden_dim,
                num_blocks=config.mlp_num_blocks,
                diffusion_step_embed_dim=config.diffusion_step_embed_dim,
            )
        # Classifier-free guidance: the learned "no condition" vector ∅ and which dims of c it replaces.
        # Always in the state dict (checkpoints keep their keys), trained only when condition dropout uses it:
        # a parameter that never gets a gradient has no business in the optimiser's or DDP's view.
        self.null_cond = nn.Parameter(torch.zeros(cond_dim), requires_grad=config.condition_dropout_prob > 0)
        if config.guidance_condition == "goal":
            self.register_buffer("drop_mask", self.encoder.goal_mask.clone(), persistent=False)
        else:
            self.register_buffer("drop_mask", torch.ones(cond_dim, dtype=torch.bool), persistent=False)
        # Training-time strings are parsed once, here. The sampler fields (noise_scheduler_type, ddpm_variance,
        # timestep_spacing, num_inference_steps) are read at each `sample` call, once a chunk: they may be
        # changed on a loaded policy.
        self.prediction_type = PredictionType.parse(config.prediction_type)
        self.schedule = NoiseSchedule.make(
            config.beta_schedule, config.num_train_timesteps, config.beta_start, config.beta_end
        )
        self._inference_schedules: dict[tuple[int, str], NoiseSchedule] = {}

    # ------------------------------------------------------------------ dtype boundary
    @property
    def dtype(self) -> torch.dtype:
        """The parameters' dtype (float32 unless the policy was moved with `.to(dtype)`)."""
        return self.null_cond.dtype

    def cast_inputs(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """A shallow copy with every floating-point tensor in the parameters' dtype (masks, ints untouched)."""
        dtype = self.dtype
        return {
            k: v.to(dtype) if isinstance(v, Tensor) and v.is_floating_point() and v.dtype != dtype else v
            for k, v in batch.items()
        }

    def encode(self, obs: dict[str, Tensor]) -> Tensor:
        """Observation history (B, n_obs_steps, ...) per key -> c: (B, cond_dim), in the parameters' dtype."""
        return self.encoder(self.cast_inputs(obs))

    # ------------------------------------------------------------------ conditioning
    def drop_condition(self, cond: Tensor, drop: Tensor) -> Tensor:
        """Replace the guidance part of c by ∅ where `drop` (B,) is True."""
        mask = drop[:, None] & self.drop_mask[None, :]  # (B, cond_dim)
        return torch.where(mask, self.null_cond.to(cond.dtype).expand_as(cond), cond)

    def guided_denoiser(
        self, cond: Tensor, guidance_scale: float, timesteps: Tensor
    ) -> Callable[[Tensor, Tensor], Tensor]:
        """The callable a sampler calls: (x_t, t) -> model output, with guidance folded in.

        Scale 1: one network call, conditional. Otherwise the conditional and unconditional inputs run as
        one batch of 2B and out = out_∅ + s (out_c - out_∅) (Ho & Salimans 2022, eq. 6). The conditioning
        of every step in `timesteps` is computed up front (`denoiser.prepare`).
        """
        if guidance_scale == 1.0:
            return prepare(self.denoiser, cond, timesteps)
        B = cond.shape[0]
        uncond = self.drop_condition(cond, torch.ones(B, dtype=torch.bool, device=cond.device))
        both = prepare(self.denoiser, torch.cat([cond, uncond], dim=0), timesteps)  # rows: (2B, cond_dim)

        def denoise(x_t: Tensor, t: Tensor) -> Tensor:
            out = both(torch.cat([x_t, x_t]), t)
            out_c, out_u = out[:B], out[B:]
            return out_u + guidance_scale * (out_c - out_u)

        return denoise

    # ------------------------------------------------------------------ training
    def compute_loss(
        self, batch: dict[str, Tensor], reduction: str = "mean", generator: torch.Generator | None = None
    ) -> tuple[Tensor, dict]:
        """L = E_{x_0, t, ε} ||target - f_θ(sqrt(ᾱ_t) x_0 + sqrt(1 - ᾱ_t) ε, t, c)||², target = ε (DDPM eq. 14), x_0 or v.

        t, ε, the condition-dropout coin and the images' random crop/shift are drawn from `generator` (a CPU
        generator), or from the global RNG when it is None.
        """
        batch = self.cast_inputs(batch)
        x0 = batch[ACTION]  # (B, horizon, A)
        B = x0.shape[0]
        if x0.shape[1] != self.config.horizon:
            raise ValueError(
                f"the batch's action chunk has {x0.shape[1]} steps but horizon={self.config.horizon}; "
                "LeRobot's dataset builds chunks from the policy's action_delta_indices, so build the dataset from this config."
            )
        cond = self.encoder(batch, generator)  # (B, cond_dim); the images' augmentation draws from `generator` too
        # K (t, ε) draws per loaded sample: training on a CPU is bound by LeRobot's per-sample data loading,
        # while K more noise levels per sample cost only network time (the image encoder still runs once).
        K = self.config.noise_samples_per_item
        x0 = x0.repeat_interleave(K, dim=0)  # (B K, horizon, A)
        cond = cond.repeat_interleave(K, dim=0)  # (B K, cond_dim)
        p = self.config.condition_dropout_prob
        dropped = torch.zeros(B * K, dtype=torch.bool, device=x0.device)
        if self.training and p > 0:
            dropped = (torch.rand(B * K, generator=generator) < p).to(x0.device)
            cond = self.drop_condition(cond, dropped)
        eps = torch.randn(x0.shape, generator=generator, dtype=x0.dtype).to(x0.device)
        t = torch.randint(0, len(self.schedule), (B * K,), generator=generator).to(x0.device)
        x_t = self.schedule.q_sample(x0, t, eps)
        out = self.denoiser(x_t, t, cond)
        target = self.schedule.training_target(x0, eps, t, self.prediction_type)
        loss = F.mse_loss(out.float(), target.float(), reduction="none")  # (B K, horizon, A), float32 in any dtype
        if self.config.do_mask_loss_for_padding and "action_is_pad" in batch:
            pad = batch["action_is_pad"].repeat_interleave(K, dim=0)
            valid = (~pad).unsqueeze(-1).to(loss.dtype)  # (B K, horizon, 1)
            per_draw = (loss * valid).sum((1, 2)) / (valid.sum((1, 2)) * loss.shape[-1]).clamp_min(1)
        else:
            per_draw = loss.mean((1, 2))  # (B K,)
        per_sample = per_draw.view(B, K).mean(1)  # (B,): the loss of each loaded sample, averaged over its draws
        with torch.no_grad():
            pred_x0, _ = self.schedule.split(out, x_t, t, self.prediction_type)
            if self.config.clip_sample:  # as the sampler uses it: near ᾱ ≈ 0, x̂_0 = (x_t - s ε̂)/a explodes
                pred_x0 = pred_x0.clamp(-self.config.clip_sample_range, self.config.clip_sample_range)
            info = {
                f"{self.prediction_type.value}_mse": float(per_sample.mean()),
                "pred_x0_mse": float(F.mse_loss(pred_x0.float(), x0.float())),
                "cond_dropped_frac": float(dropped.float().mean()),
            }
        return (per_sample.mean() if reduction == "mean" else per_sample), info

    # ------------------------------------------------------------------ sampling
    def inference_schedule(self, num_steps: int | None = None, spacing: str | None = None) -> NoiseSchedule:
        """The (cached) respaced schedule for `num_steps` and `spacing`, by default the config's sampler settings."""
        key = (num_steps or self.config.effective_num_inference_steps, spacing or self.config.timestep_spacing)
        schedule = self._inference_schedules.get(key)
        if schedule is None or schedule.alphas_cumprod.device != self.schedule.alphas_cumprod.device:
            schedule = self.schedule.for_inference(key[0], TimestepSpacing.parse(key[1]))
            self._inference_schedules[key] = schedule
        return schedule

    @torch.no_grad()
    def sample(self, cond: Tensor, noise: Tensor | None = None, generator: torch.Generator | None = None) -> Tensor:
        """Draw action chunks x_0 ~ p_θ(x_0 | c) from x_T ~ N(0, I): (B, cond_dim) -> (B, horizon, A)."""
        cfg = self.config
        B = cond.shape[0]
        if noise is None:  # x_T, and every later z of the sampler, in the dtype of c (the parameters')
            noise = torch.randn(
                (B, cfg.horizon, self.action_dim), generator=generator, device=cond.device, dtype=cond.dtype
            )
        noise = noise.to(device=cond.device, dtype=cond.dtype)
        schedule = self.inference_schedule()
        denoise = self.guided_denoiser(cond, cfg.guidance_scale, schedule.timesteps)
        clip = cfg.clip_sample_range if cfg.clip_sample else None
        if cfg.noise_scheduler_type == "DDIM":
            return ddim_sample(
                denoise, schedule, noise, prediction_type=self.prediction_type, eta=cfg.eta,
                clip_sample_range=clip, generator=generator,
            )  # fmt: skip
        return ddpm_sample(
            denoise, schedule, noise, prediction_type=self.prediction_type,
            variance=DdpmVariance.parse(cfg.ddpm_variance), clip_sample_range=clip, generator=generator,
        )  # fmt: skip


class DdpmHeadPolicy(PreTrainedPolicy):
    """A diffusion action head: DDPM training, DDPM/DDIM sampling, classifier-free guidance, EMA weights."""

    config_class = DdpmHeadConfig
    name = "ddpm_head"

    def __init__(self, config: DdpmHeadConfig, dataset_stats=None, dataset_meta=None, **kwargs):
        validation.check_config_type(config)
        super().__init__(config)
        config.validate_features()
        if dataset_meta is not None:  # lerobot-train's make_policy passes the training dataset's metadata and stats
            validation.check_dataset_features(config, dataset_meta)
        validation.check_stats(config, dataset_stats)
        self.config = config
        self.model = DdpmHeadModel(config)
        # The EMA copy is a frozen twin of `model`: saved in the checkpoint, used for sampling, never optimised.
        self.ema_model = None
        if config.use_ema:
            self.ema_model = copy.deepcopy(self.model).requires_grad_(False)
            self.ema_model.config = config  # share the config: sampler overrides must reach both
        self.register_buffer("ema_step", torch.zeros((), dtype=torch.long))
        # The training noise (t, ε, dropout) comes from the policy's own generator, whose state is saved in
        # the checkpoint: LeRobot's --resume restores the global RNG but then draws from it (a new DataLoader
        # iterator takes its base seed from it), which would shift every later draw. Seeded from the global
        # seed at construction, so `--seed` still decides everything.
        seed_gen = torch.Generator().manual_seed(torch.initial_seed())
        self.register_buffer("train_rng_state", seed_gen.get_state())
        self._train_generator: torch.Generator | None = None
        self._obs_keys = [
            k for k in (OBS_STATE, OBS_ENV_STATE, *config.image_features) if k in (config.input_features or {})
        ]
        # A distilled student: its teacher (a frozen DdpmHeadModel, not a submodule, so never in the state dict)
        # is loaded on the first training step, and a student not yet trained starts from the teacher's EMA
        # weights then. Only a student about to be trained reads the teacher here (its network must be the
        # teacher's): a trained one loads and samples without it, on any machine (e.g. from the Hub).
        self._teacher: list[DdpmHeadModel] = []
        if config.is_distilled_student and config.distill_train_steps == 0 and config.pretrained_path is None:
            distillation.check_student_matches(config, distillation.read_teacher_config(config.distill_teacher_path))
        self.reset()

    # ------------------------------------------------------------------ LeRobot hooks
    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        """LeRobot's loader, but a checkpoint that does not fit fails with one line (LeRobot: strict=False)."""
        from lerobot.utils.device_utils import resolve_safetensors_device

        validation.load_checked_state_dict(model, model_file, str(resolve_safetensors_device(map_location)))
        return model

    def get_optim_params(self) -> dict:
        return self.model.parameters()

    def reset(self) -> None:
        """Clear the observation history and the queued actions (call on env.reset())."""
        self._queues = {k: deque(maxlen=self.config.n_obs_steps) for k in self._obs_keys}
        self._queues[ACTION] = deque(maxlen=self.config.n_action_steps)

    @torch.no_grad()
    def update(self) -> None:
        """EMA step after each optimiser step: θ_ema ← d θ_ema + (1 - d) θ, d = min(decay, (1 + k)/(10 + k)).

        A distilled student also counts its distillation steps here (saved in its config)."""
        if self.config.is_distilled_student:
            self.config.distill_train_steps += 1
        if self.ema_model is None:
            return
        k = int(self.ema_step)
        decay = min(self.config.ema_decay, (1 + k) / (10 + k))
        for p_ema, p in zip(self.ema_model.parameters(), self.model.parameters(), strict=True):
            p_ema.lerp_(p.detach(), 1.0 - decay)
        for b_ema, b in zip(self.ema_model.buffers(), self.model.buffers(), strict=True):
            b_ema.copy_(b)
        self.ema_step += 1

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        """The card LeRobot's `push_model_to_hub` uploads at the end of `lerobot-train --policy.push_to_hub=true`."""
        from huggingface_hub import ModelCard

        from lerobot_ddpm_head.hub import model_card

        env = getattr(cfg, "env", None)
        train = {"steps": cfg.steps, "batch_size": cfg.batch_size, "seed": cfg.seed} if cfg is not None else None
        text = model_card(
            self.config,
            dataset_repo_id=dataset_repo_id,
            env_type=getattr(env, "type", None) if env is not None else None,
            env_task=getattr(env, "task", None) if env is not None else None,
            n_params=sum(p.numel() for p in self.model.parameters()),
            train=train,
        )
        return ModelCard(text)

    @property
    def inference_model(self) -> DdpmHeadModel:
        return self.ema_model if self.ema_model is not None else self.model

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """Training loss on a batch (see the module docstring for shapes); the batch is not modified.

        A distilled student's loss is the distillation loss against its teacher (`distillation.py`).
        """
        batch = {**batch, **self._observation_history(batch, caller="forward")}
        gen = self._training_generator()
        if self.config.is_distilled_student:
            if reduction != "mean":
                raise ValueError("a distilled student's loss is a batch mean; call forward with reduction='mean'.")
            out = distillation.distillation_loss(self.model, self.teacher(), batch, generator=gen)
        else:
            out = self.model.compute_loss(batch, reduction=reduction, generator=gen)
        self.train_rng_state.copy_(gen.get_state())  # saved with the weights: resume continues the stream
        return out

    # ------------------------------------------------------------------ distillation
    def teacher(self) -> DdpmHeadModel:
        """The frozen teacher of a distilled student, loaded once, on this policy's device.

        Loading it for a student that has not been trained yet (`distill_train_steps` == 0) also sets the
        student's weights, online and EMA, to the teacher's EMA weights, in place: an optimiser built on them
        keeps its references.
        """
        if not self._teacher:
            self._teacher.append(distillation.load_teacher(self.config))
            if self.config.distill_train_steps == 0:
                self._init_from_teacher()
        teacher = self._teacher[0]
        if teacher.null_cond.device != self.model.null_cond.device:
            teacher.to(self.model.null_cond.device)
        return teacher

    @torch.no_grad()
    def _init_from_teacher(self) -> None:
        """Both the trained network and its EMA twin start as the teacher's EMA weights (copied in place)."""
        weights = self._teacher[0].state_dict()
        self.model.load_state_dict(weights, strict=True)
        if self.ema_model is not None:
            self.ema_model.load_state_dict(weights, strict=True)

    def _training_generator(self) -> torch.Generator:
        """The generator of the training noise, restored from `train_rng_state` on first use.

        Under DDP every rank starts from rank 0's state (buffers are broadcast), so ranks > 0 re-seed from
        it and their rank: the ranks draw different noise, reproducibly.
        """
        if self._train_generator is None:
            gen = torch.Generator()
            gen.set_state(self.train_rng_state.detach().cpu())
            if torch.distributed.is_available() and torch.distributed.is_initialized():
                rank = torch.distributed.get_rank()
                if rank > 0:
                    gen.manual_seed(int(torch.randint(2**62, (1,), generator=gen)) + rank)
            self._train_generator = gen
        return self._train_generator

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs) -> Tensor:
        """Sample a chunk of `horizon` actions from the history the batch carries; return the `n_action_steps`
        from the current step on: (B, n_action_steps, A).

        Every observation key is (B, n_obs_steps, ...), oldest first, and is used as given; without the time
        axis it is accepted only when n_obs_steps == 1. The queues of `select_action` are not involved.
        """
        return self._sample_chunk(self._observation_history(batch, caller="predict_action_chunk"), noise, **kwargs)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs) -> Tensor:
        """One action (B, A) for the current observation; plans a new chunk when the queue runs dry."""
        validation.check_observation_keys(self.config, self._obs_keys, batch, "select_action")
        for k in self.config.image_features:
            validation.check_image_size(self.config, k, tuple(batch[k].shape[1:]))  # (B, C, H, W)
        for k in self._obs_keys:
            queue = self._queues[k]
            queue.append(batch[k])
            while len(queue) < queue.maxlen:  # first call after reset: repeat the first observation
                queue.append(batch[k])
        if not self._queues[ACTION]:
            obs = {k: torch.stack(list(self._queues[k]), dim=1) for k in self._obs_keys}  # (B, n_obs_steps, ...)
            chunk = self._sample_chunk(obs, noise, **kwargs)  # (B, n_action_steps, A)
            self._queues[ACTION].extend(chunk.transpose(0, 1))
        return self._queues[ACTION].popleft()

    # ------------------------------------------------------------------ helpers
    def _sample_chunk(self, obs: dict[str, Tensor], noise: Tensor | None, **kwargs) -> Tensor:
        """obs: (B, n_obs_steps, ...) per key -> (B, n_action_steps, A), refusing non-finite inputs and outputs."""
        _check_finite(obs)
        model = self.inference_model
        actions = model.sample(model.encode(obs), noise=noise, generator=kwargs.get("generator"))
        start = self.config.n_obs_steps - 1
        actions = actions[:, start : start + self.config.n_action_steps]
        if not bool(torch.isfinite(actions).all()):
            raise FloatingPointError("ddpm_head sampled non-finite actions; refusing to return them.")
        return actions

    def _observation_history(self, batch: dict[str, Tensor], caller: str) -> dict[str, Tensor]:
        """The observation keys of `batch`, each (B, n_obs_steps, ...): as given, or with the time axis added
        when n_obs_steps == 1; anything else is refused with the shape expected."""
        n = self.config.n_obs_steps
        validation.check_observation_keys(self.config, self._obs_keys, batch, caller)
        out = {}
        for k in self._obs_keys:
            x = batch[k]
            feature_shape = tuple(self.config.input_features[k].shape)
            if x.ndim == len(feature_shape) + 1 and n == 1:
                x = x.unsqueeze(1)
            if x.ndim != len(feature_shape) + 2 or x.shape[1] != n:
                expected = ", ".join(map(str, (n, *feature_shape)))
                fix = (
                    "build the batch with LeRobot's dataset from this config (its observation_delta_indices)"
                    if caller == "forward"
                    else "stack them yourself, or call select_action, which keeps the history"
                )
                raise ValueError(
                    f"{caller}: '{k}' has shape {tuple(x.shape)}, but n_obs_steps={n} needs (B, {expected}): the last "
                    f"{n} observations, oldest first; {fix}."
                )
            if k in self.config.image_features:
                validation.check_image_size(self.config, k, tuple(x.shape[2:]))
            out[k] = x
        return out


def _check_finite(obs: dict[str, Tensor]) -> None:
    for k, v in obs.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise ValueError(
                f"observation '{k}' contains NaN or inf; ddpm_head refuses to act on it. "
                "Check the sensor/env output (or its normalisation stats: min == max gives inf)."
            )
