"""Samplers: plain functions of (denoiser, schedule, x_T). Adding a sampler adds one step function.

A denoiser here is any callable ``denoise(x_t, t) -> model_output`` where ``t`` holds *training*
timesteps (B,) and the output is of the schedule's prediction type. Conditioning, guidance and EMA are the
caller's business: they are folded into the callable (see ``modeling_ddpm_head.DdpmHeadModel``).

Both samplers walk a :class:`~lerobot_ddpm_head.schedule.NoiseSchedule` from its last step index to 0.
Fewer steps means a respaced schedule (``schedule.for_inference(n, spacing)``): the loop is the same.
Inside one step, with i the step index, ᾱ = ᾱ_i, ᾱ' = ᾱ_{i-1} (1 for i = 0):

    DDPM (Ho et al. 2020, eq. 11 with x_0 from the model, then eq. 7):
        x_{i-1} = coef_x0 · x̂_0 + coef_xt · x_i + σ_i z,   σ_i² = β_i ("beta") or β̃_i ("posterior")
    DDIM (Song et al. 2021, eq. 12):
        x_{i-1} = sqrt(ᾱ') x̂_0 + sqrt(1 - ᾱ' - σ_i²) ε̂ + σ_i z,
        σ_i = η · sqrt((1 - ᾱ') / (1 - ᾱ)) · sqrt(1 - ᾱ / ᾱ')                              (eq. 16)

No noise is added at the last step (i = 0).

``clip_sample``: x̂_0 is clamped to [-r, r] (r = clip_sample_range) before it is used, and DDIM's ε̂ is then
the one the clamped x̂_0 implies, ε̂ = (x_i - sqrt(ᾱ) x̂_0) / sqrt(1 - ᾱ) (improved-diffusion's choice), so
that (x̂_0, ε̂) still explain x_i = sqrt(ᾱ) x̂_0 + sqrt(1 - ᾱ) ε̂ and the step stays on the DDIM path of
that x̂_0. diffusers instead keeps the model's ε̂, which for x_0-prediction is ε̂ = (x_i - sqrt(ᾱ) x̂_0^raw)
/ sqrt(1 - ᾱ) from the unclamped x̂_0: where the clamp bites, it steps towards the clamped x̂_0 with the
noise direction of the unclamped one (diffusers' ``use_clipped_model_output=True`` is our choice). Where
no entry is clamped the two are the same step. DDPM's step uses x̂_0 and x_i only, so the choice does not
arise there. Measured on the ring-maze checkpoint (x_0-prediction, cosine, 100 steps, trailing): about a
quarter of the x̂_0 entries are clamped at every step, yet the chunks differ by 0.0014 on average (max
0.026, normalised units) at DDIM-10 and not at all at DDIM-2 or DDIM-1 (there ε̂'s weight is 0 at the last
step and sqrt(ᾱ) ≈ 0 at the first), and both variants reach 100 % success over 50 episodes at DDIM-10 and
DDIM-2. So the consistent step costs nothing there. The variants differ most with ε-prediction, where
x̂_0 = (x_i - sqrt(1 - ᾱ) ε̂) / sqrt(ᾱ) explodes near ᾱ ≈ 0 and the clamp bites hardest (not measured).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import torch
from torch import Tensor

from lerobot_ddpm_head.enums import ConfigEnum
from lerobot_ddpm_head.schedule import NoiseSchedule, PredictionType, split

Denoiser = Callable[[Tensor, Tensor], Tensor]


class DdpmVariance(ConfigEnum, field="ddpm_variance", noun="DDPM variance"):
    """The variance σ_i² of a DDPM step; Ho et al. found both to work about equally (§3.2)."""

    BETA = "beta"  # σ² = β_t: optimal for x_0 ~ N(0, I); diffusers' "fixed_large"
    POSTERIOR = "posterior"  # σ² = β̃_t: optimal for a deterministic x_0; diffusers' "fixed_small"


class StepFn(Protocol):
    def __call__(
        self, schedule: NoiseSchedule, i: int, x_t: Tensor, model_output: Tensor, noise: Tensor | None
    ) -> Tensor: ...


def ddpm_step(
    schedule: NoiseSchedule,
    i: int,
    x_t: Tensor,
    model_output: Tensor,
    noise: Tensor | None,
    *,
    prediction_type: PredictionType = PredictionType.EPSILON,
    variance: DdpmVariance = DdpmVariance.POSTERIOR,
    clip_sample_range: float | None = None,
) -> Tensor:
    """One ancestral step x_i -> x_{i-1}, a draw from p_θ(x_{i-1} | x_i) = q(x_{i-1} | x_i, x̂_0).

    The posterior mean uses x̂_0 (clamped with a clip range) and x_i only; ε̂ is not needed."""
    ab, ab_prev = schedule.ab64[i], schedule.ab_prev64[i]
    beta = 1.0 - ab / ab_prev
    pred_x0, _ = split(model_output, x_t, math.sqrt(ab), math.sqrt(1.0 - ab), prediction_type)
    if clip_sample_range is not None:
        pred_x0 = pred_x0.clamp(-clip_sample_range, clip_sample_range)
    # posterior mean coefficients (DDPM eq. 7), in double precision
    coef_x0 = math.sqrt(ab_prev) * beta / (1.0 - ab)
    coef_xt = math.sqrt(1.0 - beta) * (1.0 - ab_prev) / (1.0 - ab)
    mean = coef_x0 * pred_x0 + coef_xt * x_t
    if i == 0 or noise is None:
        return mean
    var = beta if variance is DdpmVariance.BETA else max(beta * (1.0 - ab_prev) / (1.0 - ab), 1e-20)
    return mean + math.sqrt(var) * noise


def ddim_step(
    schedule: NoiseSchedule,
    i: int,
    x_t: Tensor,
    model_output: Tensor,
    noise: Tensor | None,
    *,
    prediction_type: PredictionType = PredictionType.EPSILON,
    eta: float = 0.0,
    clip_sample_range: float | None = None,
) -> Tensor:
    """One DDIM step x_i -> x_{i-1} (Song et al. eq. 12). η = 0: deterministic; η = 1: DDPM's β̃ variance.

    With a clip range, ε̂ is the one implied by the clamped x̂_0 (see the module docstring), which makes the
    step an affine function of (x̂_0, x_i): sqrt(ᾱ') x̂_0 + c (x_i - a x̂_0) / s = (sqrt(ᾱ') - c a / s) x̂_0 + (c / s) x_i.
    """
    ab, ab_prev = schedule.ab64[i], schedule.ab_prev64[i]
    a, s = math.sqrt(ab), math.sqrt(1.0 - ab)
    pred_x0, pred_eps = split(model_output, x_t, a, s, prediction_type)
    sigma2 = (eta**2) * (1.0 - ab_prev) / (1.0 - ab) * (1.0 - ab / ab_prev)  # eq. 16
    c = math.sqrt(max(1.0 - ab_prev - sigma2, 0.0))  # the weight of ε̂, "direction pointing to x_t"
    if clip_sample_range is None:
        x_prev = math.sqrt(ab_prev) * pred_x0 + c * pred_eps
    else:
        pred_x0 = pred_x0.clamp(-clip_sample_range, clip_sample_range)
        x_prev = (math.sqrt(ab_prev) - c * a / s) * pred_x0 + (c / s) * x_t
    if sigma2 > 0 and noise is not None:
        x_prev = x_prev + math.sqrt(sigma2) * noise
    return x_prev


def sample(
    denoise: Denoiser,
    schedule: NoiseSchedule,
    x_T: Tensor,
    step: StepFn,
    *,
    generator: torch.Generator | None = None,
    stochastic: bool = True,
) -> Tensor:
    """Run `step` from the schedule's noisiest step down to 0, calling the denoiser once per step.

    x_T: (B, ...) pure noise. Returns x_0 of the same shape. `stochastic=False` skips drawing z
    (DDIM with η = 0 needs none).
    """
    x = x_T
    batch = x.shape[0]
    for i in range(len(schedule) - 1, -1, -1):
        t = schedule.timesteps[i].expand(batch)
        model_output = denoise(x, t)
        noise = None
        if stochastic and i > 0:
            noise = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        x = step(schedule, i, x, model_output, noise)
    return x


def ddpm_sample(
    denoise: Denoiser,
    schedule: NoiseSchedule,
    x_T: Tensor,
    *,
    prediction_type: PredictionType = PredictionType.EPSILON,
    variance: DdpmVariance = DdpmVariance.POSTERIOR,
    clip_sample_range: float | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Ancestral DDPM sampling over every step of `schedule` (respace it for fewer steps)."""

    def step(s: NoiseSchedule, i: int, x: Tensor, out: Tensor, z: Tensor | None) -> Tensor:
        return ddpm_step(
            s, i, x, out, z, prediction_type=prediction_type, variance=variance, clip_sample_range=clip_sample_range
        )

    return sample(denoise, schedule, x_T, step, generator=generator, stochastic=True)


def ddim_sample(
    denoise: Denoiser,
    schedule: NoiseSchedule,
    x_T: Tensor,
    *,
    prediction_type: PredictionType = PredictionType.EPSILON,
    eta: float = 0.0,
    clip_sample_range: float | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """DDIM sampling over every step of `schedule`; deterministic given x_T when η = 0."""

    def step(s: NoiseSchedule, i: int, x: Tensor, out: Tensor, z: Tensor | None) -> Tensor:
        return ddim_step(s, i, x, out, z, prediction_type=prediction_type, eta=eta, clip_sample_range=clip_sample_range)

    return sample(denoise, schedule, x_T, step, generator=generator, stochastic=eta > 0)
