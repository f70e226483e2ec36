"""Noise schedules and the forward process q(x_t | x_0). Knows nothing about networks.

Notation follows Ho et al. (2020), "DDPM", and Nichol & Dhariwal (2021), "Improved DDPM":

    q(x_t | x_{t-1}) = N(x_t; sqrt(1 - beta_t) x_{t-1}, beta_t I)                      (DDPM eq. 2)
    alpha_t = 1 - beta_t,   alphas_cumprod[t] = prod_{s<=t} alpha_s   (written ᾱ_t)
    q(x_t | x_0)     = N(x_t; sqrt(ᾱ_t) x_0, (1 - ᾱ_t) I)                               (DDPM eq. 4)

Indices are 0-based like LeRobot's and diffusers': t = 0 is the first noising step, t = T - 1 the last.

A :class:`NoiseSchedule` is a sequence of ᾱ values. The training schedule has T of them; "sample with
fewer steps" is the same object :meth:`respaced <NoiseSchedule.respace>` to a subset of timesteps
(improved-diffusion's trick): ᾱ is kept at the kept steps and the betas are recomputed so that the
chain through the kept steps has the same marginals. Samplers never know whether they run on a full or
a respaced schedule.

Everything is built in float64 and stored as float32.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from typing import Any

import torch
from torch import Tensor, nn

from lerobot_ddpm_head.enums import ConfigEnum


class BetaSchedule(ConfigEnum, field="beta_schedule", noun="noise schedule", aliases={"cosine": "squaredcos_cap_v2"}):
    """How beta_t grows with t. Values are the names used by LeRobot's `diffusion` config (and diffusers)."""

    LINEAR = "linear"
    SCALED_LINEAR = "scaled_linear"
    # Nichol & Dhariwal (2021) eq. 17: ᾱ_t = f(t)/f(0), f(t) = cos^2(((t/T) + s) / (1 + s) · π/2).
    SQUAREDCOS_CAP_V2 = "squaredcos_cap_v2"
    SIGMOID = "sigmoid"


class PredictionType(ConfigEnum, field="prediction_type", noun="prediction target"):
    """What the denoiser is trained to output."""

    EPSILON = "epsilon"  # the added noise ε (Ho et al.)
    SAMPLE = "sample"  # the clean sample x_0
    V_PREDICTION = "v_prediction"  # v = sqrt(ᾱ) ε - sqrt(1 - ᾱ) x_0 (Salimans & Ho, 2022)


class TimestepSpacing(ConfigEnum, field="timestep_spacing", noun="spacing"):
    """Which of the T training timesteps a sampler with n < T steps visits (diffusers' names).

    The comments give step k of n; round(·) rounds halves to even (numpy's rule, which diffusers uses) and
    :func:`spaced_timesteps` computes it in exact integer arithmetic.
    """

    LEADING = "leading"  # k · (T // n), k = 0..n-1                 (DDIM paper; diffusers' default)
    TRAILING = "trailing"  # round(j · T / n) - 1, j = 1..n        (always ends at the noisiest step T - 1)
    LINSPACE = "linspace"  # round(k · (T - 1) / (n - 1)), k = 0..n-1


def make_betas(
    schedule: BetaSchedule, num_train_timesteps: int, beta_start: float = 1e-4, beta_end: float = 2e-2
) -> Tensor:
    """beta_1..beta_T as a float64 tensor of shape (T,). `beta_start`/`beta_end` are ignored by the cosine schedule."""
    T = num_train_timesteps
    if schedule is BetaSchedule.LINEAR:
        return torch.linspace(beta_start, beta_end, T, dtype=torch.float64)
    if schedule is BetaSchedule.SCALED_LINEAR:
        return torch.linspace(beta_start**0.5, beta_end**0.5, T, dtype=torch.float64) ** 2
    if schedule is BetaSchedule.SIGMOID:
        return torch.sigmoid(torch.linspace(-6, 6, T, dtype=torch.float64)) * (beta_end - beta_start) + beta_start
    if schedule is BetaSchedule.SQUAREDCOS_CAP_V2:
        # beta_t = 1 - ᾱ(t+1)/ᾱ(t), capped at 0.999 to avoid a singularity at t = T (Nichol & Dhariwal §3.2).
        s = 0.008
        steps = torch.arange(T + 1, dtype=torch.float64) / T
        f = torch.cos((steps + s) / (1 + s) * math.pi / 2) ** 2
        return torch.clamp(1 - f[1:] / f[:-1], max=0.999)
    raise AssertionError(schedule)


def _round_div(p: Tensor, q: int) -> Tensor:
    """round(p / q) for non-negative integer tensors p and an integer q > 0, halves to even (as numpy rounds),
    in exact integer arithmetic."""
    d, r = p // q, p % q
    return d + ((2 * r > q) | ((2 * r == q) & (d % 2 == 1))).long()


def spaced_timesteps(num_train_timesteps: int, num_inference_steps: int, spacing: TimestepSpacing) -> Tensor:
    """The increasing training timesteps (long, shape (n,)) that a sampler with n steps visits.

    Built from an integer index with integer arithmetic (see :class:`TimestepSpacing`), so every 1 <= n <= T
    gives n distinct steps in [0, T - 1]. diffusers computes the same values with float `arange`/`linspace`,
    which can land on the other side of an exact half (e.g. T = 100, n = 24: 37.5 -> 37) and, for
    'trailing', sometimes yields n + 1 values, the last one -1 (T = 100, n = 29, 31, 58, 62, 97).
    """
    T, n = num_train_timesteps, num_inference_steps
    if not 1 <= n <= T:
        raise ValueError(f"num_inference_steps={n} must be between 1 and num_train_timesteps={T}.")
    k = torch.arange(n, dtype=torch.long)
    if spacing is TimestepSpacing.LEADING:
        t = k * (T // n)
    elif spacing is TimestepSpacing.TRAILING:
        t = _round_div((k + 1) * T, n) - 1
    elif spacing is TimestepSpacing.LINSPACE:
        t = _round_div(k * (T - 1), n - 1) if n > 1 else k
    else:  # pragma: no cover
        raise AssertionError(spacing)
    # Consecutive exact values differ by T/n >= 1 (leading: T//n >= 1, linspace: (T-1)/(n-1) >= 1), and
    # rounding keeps a gap >= 1 a gap >= 1: the steps are strictly increasing inside [0, T - 1].
    assert int(t[0]) >= 0 and int(t[-1]) <= T - 1 and bool((t[1:] > t[:-1]).all()), (spacing, T, n)
    return t


def _extract(a: Tensor, i: Tensor, ndim: int) -> Tensor:
    """a[i] reshaped to (B, 1, ..., 1) so it broadcasts against a tensor with `ndim` dimensions."""
    return a[i].reshape(-1, *([1] * (ndim - 1)))


def split(
    model_output: Tensor, x_t: Tensor, a: Tensor | float, s: Tensor | float, prediction_type: PredictionType
) -> tuple[Tensor, Tensor]:
    """(pred_x0, pred_eps) implied by a denoiser output of the given type at the noise level of x_t.

    With x_t = a x_0 + s ε (a = sqrt(ᾱ), s = sqrt(1 - ᾱ), a² + s² = 1):
      ε-prediction: x_0 = (x_t - s ε) / a
      x_0-prediction: ε = (x_t - a x_0) / s
      v-prediction: x_0 = a x_t - s v,  ε = s x_t + a v
    a and s are Python floats (one level for every row: what a sampler step has, computed in double precision
    and costing no tensor op) or tensors that broadcast against x_t (a level per row: training).
    """
    if prediction_type is PredictionType.EPSILON:
        return (x_t - s * model_output) / a, model_output
    if prediction_type is PredictionType.SAMPLE:
        return model_output, (x_t - a * model_output) / s
    return a * x_t - s * model_output, s * x_t + a * model_output


class NoiseSchedule(nn.Module):
    """A fixed sequence of noise levels ᾱ_0 > ᾱ_1 > ... > ᾱ_{n-1} and the quantities derived from it.

    Step index i runs over the schedule's n steps; ``timesteps[i]`` is the training timestep (0..T-1) that
    step i stands for, which is what the denoiser is conditioned on. For the training schedule
    ``timesteps[i] == i``. All tensors are non-persistent buffers: they move with ``.to(device)`` but are
    never saved, since they are a pure function of the config.
    """

    def __init__(self, alphas_cumprod: Tensor, timesteps: Tensor | None = None):
        super().__init__()
        ab = alphas_cumprod.to(torch.float64)
        if ab.ndim != 1 or len(ab) == 0:
            raise ValueError(f"alphas_cumprod must be a non-empty 1-d tensor, got shape {tuple(ab.shape)}.")
        if not bool(((ab > 0) & (ab <= 1)).all()) or not bool((ab[1:] < ab[:-1]).all()):
            raise ValueError("alphas_cumprod must be strictly decreasing inside (0, 1].")
        if timesteps is None:
            timesteps = torch.arange(len(ab))
        ab_prev = torch.cat([torch.ones(1, dtype=torch.float64), ab[:-1]])  # ᾱ_{-1} := 1
        betas = 1 - ab / ab_prev  # exact for the training schedule; the respaced betas otherwise
        # (the posterior q(x_{i-1} | x_i, x_0) of a step is computed by the samplers from ab64/ab_prev64)

        f32 = {
            "alphas_cumprod": ab,
            "alphas_cumprod_prev": ab_prev,
            "betas": betas,
            "alphas": 1 - betas,
            "sqrt_alphas_cumprod": ab.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1 - ab).sqrt(),
        }
        for name, value in f32.items():
            self.register_buffer(name, value.to(torch.float32), persistent=False)
        self.register_buffer("timesteps", timesteps.to(torch.long), persistent=False)
        # float64 copy of ᾱ, kept so that respacing a respaced schedule loses no precision, and the same as
        # Python floats: a sampler step needs only scalars of step i, best computed in double precision
        # (1 - ᾱ' - σ² cancels badly in float32) and cheapest as plain floats (no tensor op per scalar).
        self._alphas_cumprod64 = ab.cpu()
        self.ab64: list[float] = ab.tolist()
        self.ab_prev64: list[float] = ab_prev.tolist()
        self._memo: dict[Hashable, Any] = {}

    def memo(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """``build()``, computed once per `key` for this schedule and kept.

        For values that are a pure function of ᾱ (and of `key`), such as a sampler's per-step coefficients
        (:mod:`~lerobot_ddpm_head.samplers`): ᾱ never changes, so they never go stale. Keep tensors out of it
        (they would not follow ``.to(device)``)."""
        memo = self.__dict__.setdefault("_memo", {})  # (also on a schedule unpickled from before it existed)
        try:
            return memo[key]
        except KeyError:
            value = memo[key] = build()
            return value

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_betas(cls, betas: Tensor) -> NoiseSchedule:
        return cls(torch.cumprod(1 - betas.to(torch.float64), dim=0))

    @classmethod
    def make(
        cls,
        beta_schedule: BetaSchedule | str,
        num_train_timesteps: int,
        beta_start: float = 1e-4,
        beta_end: float = 2e-2,
    ) -> NoiseSchedule:
        if isinstance(beta_schedule, str):
            beta_schedule = BetaSchedule.parse(beta_schedule)
        return cls.from_betas(make_betas(beta_schedule, num_train_timesteps, beta_start, beta_end))

    def respace(self, keep: Tensor) -> NoiseSchedule:
        """The schedule restricted to the step indices `keep` (increasing).

        ᾱ at the kept steps is unchanged, so q(x_t | x_0) is the same there; the betas become
        beta'_k = 1 - ᾱ_{keep[k]} / ᾱ_{keep[k-1]} (Nichol & Dhariwal, appendix). Respacing composes.
        """
        keep = torch.as_tensor(keep, dtype=torch.long).cpu()
        if keep.ndim != 1 or len(keep) == 0 or not bool((keep[1:] > keep[:-1]).all()):
            raise ValueError("respace() needs a non-empty increasing 1-d tensor of step indices.")
        if int(keep[0]) < 0 or int(keep[-1]) >= len(self):
            raise ValueError(f"respace() indices must lie in [0, {len(self) - 1}], got {keep.tolist()}.")
        out = NoiseSchedule(self._alphas_cumprod64[keep], self.timesteps.cpu()[keep])
        return out.to(self.alphas_cumprod.device)

    def for_inference(self, num_inference_steps: int, spacing: TimestepSpacing | str) -> NoiseSchedule:
        """The respaced schedule that a sampler with `num_inference_steps` steps walks down."""
        if isinstance(spacing, str):
            spacing = TimestepSpacing.parse(spacing)
        if num_inference_steps == len(self):
            return self
        return self.respace(spaced_timesteps(len(self), num_inference_steps, spacing))

    def __len__(self) -> int:
        return len(self._alphas_cumprod64)

    # ------------------------------------------------------------------ q(x_t | x_0)
    def q_sample(self, x0: Tensor, i: Tensor, eps: Tensor) -> Tensor:
        """x_t = sqrt(ᾱ_t) x_0 + sqrt(1 - ᾱ_t) ε: a draw from q(x_t | x_0) in one shot (DDPM eq. 4).

        x0, eps: (B, ...); i: (B,) step indices.
        """
        return (
            _extract(self.sqrt_alphas_cumprod, i, x0.ndim) * x0
            + _extract(self.sqrt_one_minus_alphas_cumprod, i, x0.ndim) * eps
        )

    # ------------------------------------------------------------------ conversions between targets
    def training_target(self, x0: Tensor, eps: Tensor, i: Tensor, prediction_type: PredictionType) -> Tensor:
        """What the denoiser should output at step i for a sample built from (x0, eps)."""
        if prediction_type is PredictionType.EPSILON:
            return eps
        if prediction_type is PredictionType.SAMPLE:
            return x0
        return self.velocity(x0, eps, i)

    def velocity(self, x0: Tensor, eps: Tensor, i: Tensor) -> Tensor:
        """v = sqrt(ᾱ_t) ε - sqrt(1 - ᾱ_t) x_0."""
        return (
            _extract(self.sqrt_alphas_cumprod, i, x0.ndim) * eps
            - _extract(self.sqrt_one_minus_alphas_cumprod, i, x0.ndim) * x0
        )

    def split(
        self, model_output: Tensor, x_t: Tensor, i: Tensor, prediction_type: PredictionType
    ) -> tuple[Tensor, Tensor]:
        """(pred_x0, pred_eps) implied by a denoiser output of the given type at step indices i (B,): :func:`split`
        with a = sqrt(ᾱ_i), s = sqrt(1 - ᾱ_i) looked up per row."""
        a = _extract(self.sqrt_alphas_cumprod, i, x_t.ndim)
        s = _extract(self.sqrt_one_minus_alphas_cumprod, i, x_t.ndim)
        return split(model_output, x_t, a, s, prediction_type)

    def score(self, eps: Tensor, i: Tensor) -> Tensor:
        """∇_x log q(x_t) ≈ -ε / sqrt(1 - ᾱ_t): noise prediction and score matching are one object."""
        return -eps / _extract(self.sqrt_one_minus_alphas_cumprod, i, eps.ndim)

    def eps_from_score(self, score: Tensor, i: Tensor) -> Tensor:
        return -score * _extract(self.sqrt_one_minus_alphas_cumprod, i, score.ndim)

    def extra_repr(self) -> str:
        return f"steps={len(self)}, timesteps=[{int(self.timesteps[0])}..{int(self.timesteps[-1])}]"
