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

Once the setting is fixed (prediction type, η or variance, clip range or none), both steps are
x_{i-1} = α_i u + β_i w + σ_i z for a pair (u, w) that the setting picks, (clamp(x̂_0), x_i) for instance; α_i,
β_i, σ_i are computed in double precision once per schedule and setting (:class:`AffineStep`), so that a
step is a few small tensor ops and no per-step scalar arithmetic.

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
from typing import NamedTuple, Protocol

import torch
from torch import Tensor

from lerobot_ddpm_head.enums import ConfigEnum
from lerobot_ddpm_head.schedule import NoiseSchedule, PredictionType

Denoiser = Callable[[Tensor, Tensor], Tensor]


class DdpmVariance(ConfigEnum, field="ddpm_variance", noun="DDPM variance"):
    """The variance σ_i² of a DDPM step; Ho et al. found both to work about equally (§3.2)."""

    BETA = "beta"  # σ² = β_t: optimal for x_0 ~ N(0, I); diffusers' "fixed_large"
    POSTERIOR = "posterior"  # σ² = β̃_t: optimal for a deterministic x_0; diffusers' "fixed_small"


class StepFn(Protocol):
    def __call__(
        self, schedule: NoiseSchedule, i: int, x_t: Tensor, model_output: Tensor, noise: Tensor | None
    ) -> Tensor: ...


class AffineStep(NamedTuple):
    """The constants of step i once the sampler setting is fixed: every step above is

        x_{i-1} = alpha · u + beta · w + sigma · z

    with (u, w) = (clamp(x̂_0), x_i) under a clip range. Without one, (u, w) = (out, x_i) for x_0- and
    v-prediction, where x̂_0 and ε̂ are affine in (out, x_i) with weights of order 1; for ε-prediction
    (x̂_0, out) (DDIM) or (x̂_0, x_i) (DDPM), with x̂_0 = (x_i - s ε̂) / a formed as
    :func:`~lerobot_ddpm_head.schedule.split` forms it: folding its 1/a (≈ 2500 where ᾱ ≈ 0) into the weights
    would round differently. a = sqrt(ᾱ_i), s = sqrt(1 - ᾱ_i); sigma = 0 means no noise.
    All are Python floats computed in double precision, once per schedule and setting (:func:`ddim_steps`,
    :func:`ddpm_steps`): a step is 2 tensor ops (x_0- or v-prediction without a clip range; 3 with one, the
    clamp) to 6 (ε- or v-prediction with a clip range, which form x̂_0 first), plus 1 for the noise.
    """

    a: float
    s: float
    alpha: float
    beta: float
    sigma: float
    w_is_output: bool  # w = out rather than x_i (DDIM, ε-prediction, no clip range)


def ddim_steps(
    schedule: NoiseSchedule, prediction_type: PredictionType, eta: float, clipped: bool
) -> tuple[AffineStep, ...]:
    """Every step of DDIM on `schedule` as an :class:`AffineStep`, index i = step i; cached on the schedule.

    With q = sqrt(ᾱ'), c = sqrt(1 - ᾱ' - σ_i²) (eq. 12, 16), x_{i-1} = q x̂_0 + c ε̂ + σ_i z becomes
      clamped x̂_0 (any type), or x_0-prediction: ε̂ = (x_i - a x̂_0) / s, so α = q - c a / s on x̂_0, β = c / s on x_i;
      ε-prediction, no clip:   α = q on x̂_0 = (x_i - s ε̂) / a, β = c on ε̂ = out;
      v-prediction, no clip:   x̂_0 = a x_i - s v, ε̂ = s x_i + a v, so α = c a - q s on v, β = q a + c s on x_i.
    """

    def build() -> tuple[AffineStep, ...]:
        steps = []
        for ab, ab_prev in zip(schedule.ab64, schedule.ab_prev64, strict=True):
            a, s, q = math.sqrt(ab), math.sqrt(1.0 - ab), math.sqrt(ab_prev)
            sigma2 = (eta**2) * (1.0 - ab_prev) / (1.0 - ab) * (1.0 - ab / ab_prev)  # eq. 16
            c = math.sqrt(max(1.0 - ab_prev - sigma2, 0.0))  # the weight of ε̂, "direction pointing to x_t"
            if clipped or prediction_type is PredictionType.SAMPLE:
                alpha, beta = q - c * a / s, c / s
            elif prediction_type is PredictionType.EPSILON:
                alpha, beta = q, c
            else:
                alpha, beta = c * a - q * s, q * a + c * s
            w_is_output = not clipped and prediction_type is PredictionType.EPSILON
            steps.append(AffineStep(a, s, alpha, beta, math.sqrt(sigma2), w_is_output))
        return tuple(steps)

    return schedule.memo(("ddim", prediction_type, float(eta), clipped), build)


def ddpm_steps(
    schedule: NoiseSchedule, prediction_type: PredictionType, variance: DdpmVariance, clipped: bool
) -> tuple[AffineStep, ...]:
    """Every step of ancestral DDPM on `schedule` as an :class:`AffineStep`; cached on the schedule.

    The posterior mean (DDPM eq. 7) is μ = k_0 x̂_0 + k_t x_i with k_0 = sqrt(ᾱ') β_i / (1 - ᾱ),
    k_t = sqrt(1 - β_i) (1 - ᾱ') / (1 - ᾱ), β_i = 1 - ᾱ / ᾱ'; so α = k_0 on x̂_0 (clamped, x_0- or
    ε-prediction) and β = k_t on x_i, and for v-prediction without a clip range, x̂_0 = a x_i - s v gives
    α = -k_0 s on v, β = k_0 a + k_t on x_i. σ_i = sqrt(β_i) or sqrt(β̃_i), β̃_i = β_i (1 - ᾱ') / (1 - ᾱ);
    σ_0 = 0 (no noise at the last step).
    """

    def build() -> tuple[AffineStep, ...]:
        steps = []
        for i, (ab, ab_prev) in enumerate(zip(schedule.ab64, schedule.ab_prev64, strict=True)):
            a, s = math.sqrt(ab), math.sqrt(1.0 - ab)
            beta_i = 1.0 - ab / ab_prev
            k0 = math.sqrt(ab_prev) * beta_i / (1.0 - ab)
            kt = math.sqrt(1.0 - beta_i) * (1.0 - ab_prev) / (1.0 - ab)
            if not clipped and prediction_type is PredictionType.V_PREDICTION:
                alpha, beta = -k0 * s, k0 * a + kt
            else:
                alpha, beta = k0, kt
            var = beta_i if variance is DdpmVariance.BETA else max(beta_i * (1.0 - ab_prev) / (1.0 - ab), 1e-20)
            steps.append(AffineStep(a, s, alpha, beta, math.sqrt(var) if i > 0 else 0.0, False))
        return tuple(steps)

    return schedule.memo(("ddpm", prediction_type, variance, clipped), build)


def affine_step(
    k: AffineStep,
    x_t: Tensor,
    model_output: Tensor,
    noise: Tensor | None,
    prediction_type: PredictionType,
    clip_sample_range: float | None,
) -> Tensor:
    """x_{i-1} = α u + β w + σ z for the constants `k` of one step (see :class:`AffineStep`).

    x̂_0 is formed only where it is needed (a clip range, or ε-prediction), and then exactly as
    :func:`~lerobot_ddpm_head.schedule.split` forms it. No input is modified in place.
    """
    if clip_sample_range is not None:
        if prediction_type is PredictionType.SAMPLE:
            pred_x0 = model_output
        elif prediction_type is PredictionType.EPSILON:
            pred_x0 = (x_t - k.s * model_output) / k.a
        else:
            pred_x0 = k.a * x_t - k.s * model_output
        u, w = pred_x0.clamp(-clip_sample_range, clip_sample_range), x_t
    elif prediction_type is PredictionType.EPSILON:
        u, w = (x_t - k.s * model_output) / k.a, model_output if k.w_is_output else x_t
    else:
        u, w = model_output, x_t
    x_prev = torch.add(w * k.beta, u, alpha=k.alpha)
    if k.sigma > 0 and noise is not None:
        x_prev = torch.add(x_prev, noise, alpha=k.sigma)
    return x_prev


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

    The posterior mean uses x̂_0 (clamped with a clip range) and x_i only; ε̂ is not needed. The coefficients
    are those of :func:`ddpm_steps`, computed once per schedule."""
    k = ddpm_steps(schedule, prediction_type, variance, clip_sample_range is not None)[i]
    return affine_step(k, x_t, model_output, noise, prediction_type, clip_sample_range)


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
    The coefficients are those of :func:`ddim_steps`, computed once per schedule.
    """
    k = ddim_steps(schedule, prediction_type, eta, clip_sample_range is not None)[i]
    return affine_step(k, x_t, model_output, noise, prediction_type, clip_sample_range)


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
    timesteps = schedule.timesteps.view(-1, 1).expand(-1, x.shape[0]).unbind(0)  # step i: (B,), one op for all
    for i in range(len(schedule) - 1, -1, -1):
        model_output = denoise(x, timesteps[i])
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

    steps = ddpm_steps(schedule, prediction_type, variance, clip_sample_range is not None)

    def step(s: NoiseSchedule, i: int, x: Tensor, out: Tensor, z: Tensor | None) -> Tensor:
        return affine_step(steps[i], x, out, z, prediction_type, clip_sample_range)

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

    steps = ddim_steps(schedule, prediction_type, eta, clip_sample_range is not None)

    def step(s: NoiseSchedule, i: int, x: Tensor, out: Tensor, z: Tensor | None) -> Tensor:
        return affine_step(steps[i], x, out, z, prediction_type, clip_sample_range)

    return sample(denoise, schedule, x_T, step, generator=generator, stochastic=eta > 0)
