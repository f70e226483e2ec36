"""Samplers against diffusers' schedulers (a test-only oracle) and exactly solvable cases."""

import math

import pytest
import torch

from lerobot_ddpm_head.samplers import (
    DdpmVariance,
    ddim_sample,
    ddim_step,
    ddim_steps,
    ddpm_sample,
    ddpm_step,
    ddpm_steps,
)
from lerobot_ddpm_head.schedule import NoiseSchedule, PredictionType, TimestepSpacing, spaced_timesteps, split

diffusers = pytest.importorskip("diffusers")

T = 100
SHAPE = (3, 8, 2)
# a float32 result is only as exact as float32 is: |x| ~ 60 (x̂_0 near ᾱ ≈ 0, unclipped) has ulp ~ 4e-6
F32 = 4 * torch.finfo(torch.float32).eps


def _ours(ref, n, spacing):
    """Our respaced schedule built on the oracle's float32 ᾱ, so that the single-step comparisons test the step
    formulas alone (ᾱ itself is compared above; ours is cumulated in float64, diffusers' in float32, and
    x_0 = (x_t - sqrt(1-ᾱ) ε)/sqrt(ᾱ) amplifies that last-bit difference beyond 1e-5 at small t)."""
    return NoiseSchedule(ref.alphas_cumprod).for_inference(n, spacing)


def _in_float64(ref):
    """Run the oracle in float64: diffusers computes β'_t = 1 - ᾱ_t / ᾱ_{t-1} in float32, which cancels
    catastrophically for small β (relative error ~1e-3 at β ~ 1e-4); ours derives it in float64 and stores
    float32. Comparing float32 results against a float64 oracle checks that ours is accurate, not just alike."""
    ref.alphas_cumprod = ref.alphas_cumprod.double()
    ref.one = torch.tensor(1.0, dtype=torch.float64)
    ref.final_alpha_cumprod = torch.tensor(1.0, dtype=torch.float64)
    return ref


def _model_output(t: int) -> torch.Tensor:
    # any deterministic function of t stands in for a network
    g = torch.Generator().manual_seed(1000 + int(t))
    return torch.randn(SHAPE, generator=g)


@pytest.mark.parametrize("beta_schedule", ["linear", "scaled_linear", "squaredcos_cap_v2"])
def test_betas_alphas_cumprod_and_add_noise_match_diffusers(beta_schedule):
    ref = diffusers.DDPMScheduler(num_train_timesteps=T, beta_schedule=beta_schedule)
    ours = NoiseSchedule.make(beta_schedule, T)
    torch.testing.assert_close(ours.betas, ref.betas, atol=1e-5, rtol=0)
    torch.testing.assert_close(ours.alphas_cumprod, ref.alphas_cumprod, atol=1e-5, rtol=0)
    x0, eps, t = torch.randn(SHAPE), torch.randn(SHAPE), torch.tensor([0, 42, 99])
    torch.testing.assert_close(ours.q_sample(x0, t, eps), ref.add_noise(x0, eps, t), atol=1e-5, rtol=0)


def test_sigmoid_betas_match_diffusers_ddpm():
    ref = diffusers.DDPMScheduler(num_train_timesteps=T, beta_schedule="sigmoid")
    torch.testing.assert_close(NoiseSchedule.make("sigmoid", T).alphas_cumprod, ref.alphas_cumprod, atol=1e-5, rtol=0)


@pytest.mark.parametrize("beta_schedule", ["linear", "squaredcos_cap_v2", "sigmoid"])
@pytest.mark.parametrize("ptype", ["epsilon", "sample", "v_prediction"])
@pytest.mark.parametrize("spacing", ["leading", "trailing", "linspace"])
@pytest.mark.parametrize("variance", ["posterior", "beta"])
@pytest.mark.parametrize("clip", [None, 1.0])
@pytest.mark.parametrize("n", [100, 10])
def test_ddpm_steps_match_diffusers(beta_schedule, ptype, spacing, variance, clip, n):
    ref = diffusers.DDPMScheduler(
        num_train_timesteps=T,
        beta_schedule=beta_schedule,
        prediction_type=ptype,
        timestep_spacing=spacing,
        variance_type="fixed_small" if variance == "posterior" else "fixed_large",
        clip_sample=clip is not None,
        clip_sample_range=clip or 1.0,
    )
    ref.set_timesteps(n)
    sched = _ours(ref, n, spacing)
    ref = _in_float64(ref)
    assert sched.timesteps.flip(0).tolist() == ref.timesteps.tolist()
    x = torch.randn(SHAPE, generator=torch.Generator().manual_seed(0))
    for i in range(n - 1, -1, -1):
        t = int(sched.timesteps[i])
        out = _model_output(t)
        # the same draw diffusers makes inside step() (float64, since its inputs are)
        noise = torch.randn(SHAPE, generator=torch.Generator().manual_seed(t), dtype=torch.float64).float()
        expected = ref.step(out.double(), t, x.double(), generator=torch.Generator().manual_seed(t)).prev_sample
        got = ddpm_step(
            sched,
            i,
            x,
            out,
            noise,
            prediction_type=PredictionType(ptype),
            variance=DdpmVariance(variance),
            clip_sample_range=clip,
        )
        if not (i == 0 and t > 0 and variance == "beta"):
            # (diffusers adds β-noise at a last step that is not t = 0, as with trailing spacing; we never
            # noise the final sample, as in Ho et al.'s Algorithm 2)
            torch.testing.assert_close(got.double(), expected, atol=1e-5, rtol=F32)
        x = expected.float()  # both continue from the same x: float32 rounding must not compound


@pytest.mark.parametrize("beta_schedule", ["linear", "scaled_linear", "squaredcos_cap_v2"])
@pytest.mark.parametrize("ptype", ["epsilon", "sample", "v_prediction"])
@pytest.mark.parametrize(
    "spacing,n", [("leading", 10), ("leading", 7), ("trailing", 10), ("trailing", 4), ("linspace", 100)]
)
@pytest.mark.parametrize("eta", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("clip", [None, 1.0])
def test_ddim_steps_match_diffusers(beta_schedule, ptype, spacing, n, eta, clip):
    """Every spacing both support: diffusers' DDIM steps from t to t - T//n, which is the visited previous
    step for 'leading', for 'trailing' when n divides T, and for 'linspace' only when n = T. With clipping,
    diffusers' `use_clipped_model_output=True` is our choice: ε̂ recomputed from the clamped x̂_0."""
    ref = diffusers.DDIMScheduler(
        num_train_timesteps=T,
        beta_schedule=beta_schedule,
        prediction_type=ptype,
        timestep_spacing=spacing,
        clip_sample=clip is not None,
        clip_sample_range=clip or 1.0,
    )
    ref.set_timesteps(n)
    sched = _ours(ref, n, spacing)
    ref = _in_float64(ref)
    assert sched.timesteps.flip(0).tolist() == ref.timesteps.tolist()
    x = torch.randn(SHAPE, generator=torch.Generator().manual_seed(0))
    for i in range(n - 1, -1, -1):
        t = int(sched.timesteps[i])
        out = _model_output(t)
        noise = torch.randn(SHAPE, generator=torch.Generator().manual_seed(t))
        variance_noise = noise.double() if eta > 0 else None
        expected = ref.step(
            out.double(), t, x.double(), eta=eta, variance_noise=variance_noise, use_clipped_model_output=True
        ).prev_sample
        got = ddim_step(sched, i, x, out, noise, prediction_type=PredictionType(ptype), eta=eta, clip_sample_range=clip)
        torch.testing.assert_close(got.double(), expected, atol=1e-5, rtol=F32)
        x = expected.float()


@pytest.mark.parametrize("T_", [100, 1000])
@pytest.mark.parametrize("spacing", ["leading", "trailing", "linspace"])
def test_spaced_timesteps_match_diffusers_for_every_step_count(spacing, T_):
    """diffusers builds the steps with float arange/linspace; ours are exact. Two kinds of n differ, and are
    checked for what they are instead of skipped: (1) 'trailing' n where diffusers' arange(T, 0, -T/n) yields
    n + 1 values, the extra one -1 (T = 100: n = 29, 31, 58, 62, 97): the other n must be ours; (2) positions
    whose exact value is a half (j·T/n or k·(T - 1)/(n - 1) = m + 1/2), where diffusers' float lands on either
    side of the tie and ours rounds to even: there the two may differ by one, nowhere else."""
    ref = diffusers.DDIMScheduler(num_train_timesteps=T_, timestep_spacing=spacing)
    extra = []
    for n in range(1, T_ + 1):
        ref.set_timesteps(n)
        theirs = ref.timesteps.flip(0).long()
        if len(theirs) == n + 1:
            assert spacing == "trailing" and int(theirs[0]) == -1, (n, theirs)
            extra.append(n)
            theirs = theirs[1:]
        ours = spaced_timesteps(T_, n, TimestepSpacing(spacing))
        k = torch.arange(n)
        if spacing == "trailing":
            num, den = (k + 1) * T_, n
        elif spacing == "linspace" and n > 1:
            num, den = k * (T_ - 1), n - 1
        else:
            num, den = k, 1  # leading is exact in both
        tie = (2 * num) % den == 0
        tie &= num % den != 0
        assert torch.equal(ours[~tie], theirs[~tie]), n
        assert bool(((ours - theirs)[tie].abs() <= 1).all()), n
    if spacing == "trailing":
        assert extra, "diffusers' arange no longer yields n + 1 steps: the note in spaced_timesteps is stale"


def test_clipped_ddim_step_uses_the_eps_that_the_clamped_x0_implies():
    """Where the clamp bites, x_{i-1} = sqrt(ᾱ') x̂_0c + sqrt(1 - ᾱ' - σ²) (x_i - sqrt(ᾱ) x̂_0c) / sqrt(1 - ᾱ) + σ z,
    x̂_0c = clamp(x̂_0), not the diffusers default that keeps the model's ε̂ (a different step)."""
    sched = NoiseSchedule.make("squaredcos_cap_v2", T).for_inference(10, "trailing")
    x = torch.randn(SHAPE, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    z = torch.randn(SHAPE, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    for ptype in PredictionType:
        out = 3 * torch.randn(SHAPE, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
        for i, eta in ((7, 0.0), (7, 0.5), (3, 1.0)):
            ab, ab_prev = sched.ab64[i], sched.ab_prev64[i]
            a, s = math.sqrt(ab), math.sqrt(1 - ab)
            x0, eps = split(out, x, a, s, ptype)
            assert bool((x0.abs() > 1).any()) and bool((x0.abs() < 1).any())  # the clamp bites, somewhere
            x0c = x0.clamp(-1, 1)
            sigma2 = eta**2 * (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
            c = math.sqrt(1 - ab_prev - sigma2)
            expected = math.sqrt(ab_prev) * x0c + c * (x - a * x0c) / s + math.sqrt(sigma2) * z
            got = ddim_step(sched, i, x, out, z, prediction_type=ptype, eta=eta, clip_sample_range=1.0)
            torch.testing.assert_close(got, expected, atol=1e-12, rtol=1e-12)
            with_model_eps = math.sqrt(ab_prev) * x0c + c * eps + math.sqrt(sigma2) * z
            assert not torch.allclose(got, with_model_eps, atol=1e-3), (ptype, i)


def test_clipping_changes_nothing_where_no_entry_is_clamped():
    sched = NoiseSchedule.make("linear", T).for_inference(10, "leading")
    x = 0.3 * torch.randn(SHAPE, generator=torch.Generator().manual_seed(0))
    out = 0.5 * torch.rand(SHAPE, generator=torch.Generator().manual_seed(1))  # x̂_0 inside [-1, 1]
    for step in (ddim_step, ddpm_step):
        clipped = step(sched, 4, x, out, None, prediction_type=PredictionType.SAMPLE, clip_sample_range=1.0)
        plain = step(sched, 4, x, out, None, prediction_type=PredictionType.SAMPLE, clip_sample_range=None)
        torch.testing.assert_close(clipped, plain, atol=1e-6, rtol=1e-6)


def test_oracle_eps_recovers_x0_in_one_ddim_step():
    """With the true ε, one DDIM step from any x_t to ᾱ' = 1 returns x_0 exactly."""
    full = NoiseSchedule.make("squaredcos_cap_v2", T)
    x0, eps = torch.randn(SHAPE), torch.randn(SHAPE)
    for t in (5, 50, 90):
        one = full.respace(torch.tensor([t]))  # a one-step schedule: ᾱ_prev = 1
        x_t = full.q_sample(x0, torch.full((SHAPE[0],), t), eps)
        x_hat = ddim_sample(lambda x, tt: eps, one, x_t)
        torch.testing.assert_close(x_hat, x0, atol=1e-4, rtol=1e-4)


def test_sampling_a_point_mass_with_its_exact_denoiser_returns_it():
    """For data x_0 = c (a point mass) the exact ε-predictor is ε(x_t, t) = (x_t - sqrt(ᾱ_t) c) / sqrt(1 - ᾱ_t);
    DDPM and DDIM must then land on c from any noise."""
    full = NoiseSchedule.make("linear", T)
    c = torch.tensor([0.5, -0.25])

    def exact_eps(x, t):
        a = full.sqrt_alphas_cumprod[t][:, None]
        s = full.sqrt_one_minus_alphas_cumprod[t][:, None]
        return (x - a * c) / s

    x_T = torch.randn(64, 2, generator=torch.Generator().manual_seed(0))
    for sched in (full, full.for_inference(10, "trailing")):
        torch.testing.assert_close(ddim_sample(exact_eps, sched, x_T), c.expand(64, 2), atol=1e-4, rtol=0)
        out = ddpm_sample(exact_eps, sched, x_T, generator=torch.Generator().manual_seed(1))
        torch.testing.assert_close(out, c.expand(64, 2), atol=1e-4, rtol=0)


def test_ddim_eta0_is_deterministic_given_xT_and_ddpm_is_not():
    sched = NoiseSchedule.make("squaredcos_cap_v2", T).for_inference(10, "trailing")
    net = torch.nn.Linear(2, 2)
    denoise = lambda x, t: net(x) * 0.1  # noqa: E731
    x_T = torch.randn(8, 2)
    with torch.no_grad():
        a = ddim_sample(denoise, sched, x_T, generator=torch.Generator().manual_seed(1))
        b = ddim_sample(denoise, sched, x_T, generator=torch.Generator().manual_seed(2))
        c = ddpm_sample(denoise, sched, x_T, generator=torch.Generator().manual_seed(1))
        d = ddpm_sample(denoise, sched, x_T, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b)
    assert not torch.allclose(c, d)


def test_clip_sample_bounds_the_final_sample():
    sched = NoiseSchedule.make("squaredcos_cap_v2", T).for_inference(5, "trailing")
    far = lambda x, t: -10 * torch.ones_like(x)  # noqa: E731  (an ε that pushes x_0 far out)
    x = ddim_sample(far, sched, torch.randn(4, 3), clip_sample_range=1.0)
    assert float(x.abs().max()) <= 1.0 + 1e-6
    x = ddim_sample(far, sched, torch.randn(4, 3), clip_sample_range=None)
    assert float(x.abs().max()) > 1.0


# ---------------------------------------------------------------------- the fast steps against the equations
# A straightforward implementation of each step, as the papers write it: x̂_0 and ε̂ from `split`, the clamp,
# then DDIM eq. 12 (with ε̂ recomputed from the clamped x̂_0) or the DDPM posterior (eq. 7) plus σ z.


def _reference_ddim_step(sched, i, x, out, z, ptype, eta, clip):
    ab, ab_prev = sched.ab64[i], sched.ab_prev64[i]
    a, s = math.sqrt(ab), math.sqrt(1 - ab)
    x0, eps = split(out, x, a, s, ptype)
    if clip is not None:
        x0 = x0.clamp(-clip, clip)
        eps = (x - a * x0) / s
    sigma2 = eta**2 * (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
    x_prev = math.sqrt(ab_prev) * x0 + math.sqrt(max(1 - ab_prev - sigma2, 0)) * eps
    return x_prev + math.sqrt(sigma2) * z if sigma2 > 0 and z is not None else x_prev


def _reference_ddpm_step(sched, i, x, out, z, ptype, variance, clip):
    ab, ab_prev = sched.ab64[i], sched.ab_prev64[i]
    beta = 1 - ab / ab_prev
    x0, _ = split(out, x, math.sqrt(ab), math.sqrt(1 - ab), ptype)
    if clip is not None:
        x0 = x0.clamp(-clip, clip)
    mean = math.sqrt(ab_prev) * beta / (1 - ab) * x0 + math.sqrt(1 - beta) * (1 - ab_prev) / (1 - ab) * x
    if i == 0 or z is None:
        return mean
    var = beta if variance is DdpmVariance.BETA else max(beta * (1 - ab_prev) / (1 - ab), 1e-20)
    return mean + math.sqrt(var) * z


SETTINGS = [("ddim", eta) for eta in (0.0, 0.5, 1.0)] + [("ddpm", v) for v in DdpmVariance]
SCHEDULES = [("linear", 100, "leading"), ("squaredcos_cap_v2", 10, "trailing"), ("squaredcos_cap_v2", 7, "leading"),
             ("squaredcos_cap_v2", 2, "trailing"), ("sigmoid", 1, "trailing")]  # fmt: skip


def _fast_and_reference(kind, knob, ptype, clip):
    """(the step under test, the reference step) for DDIM with η = knob or DDPM with variance = knob."""
    if kind == "ddim":

        def fast(sc, i, x, out, z):
            return ddim_step(sc, i, x, out, z, prediction_type=ptype, eta=knob, clip_sample_range=clip)

        def ref(sc, i, x, out, z):
            return _reference_ddim_step(sc, i, x, out, z, ptype, knob, clip)

    else:

        def fast(sc, i, x, out, z):
            return ddpm_step(sc, i, x, out, z, prediction_type=ptype, variance=knob, clip_sample_range=clip)

        def ref(sc, i, x, out, z):
            return _reference_ddpm_step(sc, i, x, out, z, ptype, knob, clip)

    return fast, ref


def _f64(t):
    return None if t is None else t.double()


@pytest.mark.parametrize("kind,knob", SETTINGS)
@pytest.mark.parametrize("ptype", list(PredictionType))
@pytest.mark.parametrize("clip", [None, 1.0])
def test_every_fast_step_equals_the_reference_equations(kind, knob, ptype, clip):
    """Every step of every schedule, from random (x_i, out, z), with the noise given and not.

    float64: equal to 1e-12. float32: within 1e-6 of the exact step (the reference in float64 on the same
    inputs); for ε-prediction within 1e-6 of the float32 reference instead, since there x̂_0 = (x_i - s ε̂) / a
    loses up to ~1e-5 to float32 rounding at small ᾱ in either implementation (both form it the same way).
    """
    fast, ref = _fast_and_reference(kind, knob, ptype, clip)
    g = torch.Generator().manual_seed(0)
    for beta_schedule, n, spacing in SCHEDULES:
        sched = NoiseSchedule.make(beta_schedule, T).for_inference(n, spacing)
        for i in range(n):
            x, out, z = (torch.randn((8, 16, 2), generator=g) for _ in range(3))
            out = 2 * out  # so that the clamp bites somewhere
            for noise in (z, None):
                x_in, out_in = x.clone(), out.clone()
                got = fast(sched, i, x, out, noise)
                assert torch.equal(x, x_in) and torch.equal(out, out_in)  # inputs untouched
                exact = ref(sched, i, x.double(), out.double(), _f64(noise))
                torch.testing.assert_close(
                    fast(sched, i, x.double(), out.double(), _f64(noise)), exact, rtol=1e-12, atol=1e-12
                )
                if ptype is PredictionType.EPSILON:
                    torch.testing.assert_close(got, ref(sched, i, x, out, noise), rtol=1e-6, atol=1e-6)
                else:
                    torch.testing.assert_close(got.double(), exact, rtol=1e-6, atol=1e-6)


def _reference_sample(ref, sched, denoise, x_T, generator, stochastic, noise_dtype=None):
    x = x_T
    for i in range(len(sched) - 1, -1, -1):
        out = denoise(x, sched.timesteps[i].expand(x.shape[0]))
        z = None
        if stochastic and i > 0:
            z = torch.randn(x.shape, generator=generator, dtype=noise_dtype or x.dtype).to(x.dtype)
        x = ref(sched, i, x, out, z)
    return x


@pytest.mark.parametrize("kind,knob", SETTINGS)
@pytest.mark.parametrize("ptype", list(PredictionType))
@pytest.mark.parametrize("clip", [None, 1.0])
def test_fast_samplers_equal_the_reference_loop(kind, knob, ptype, clip):
    """Whole chains through a fixed nonlinear denoiser, with the same noise draws. float64: equal to 1e-10.
    float32: within 5e-5 of the float64 chain; over up to 100 steps the float32 rounding of each step is
    carried and amplified, which leaves both this and the textbook reference in float32 ~1e-5 off it."""
    W = torch.randn(32, 32, generator=torch.Generator().manual_seed(3), dtype=torch.float64) / 4

    def denoise(x, t):
        return 2 * torch.tanh(x.flatten(1) @ W.to(x.dtype)).view_as(x) * (1 + t.to(x.dtype)[:, None, None] / T)

    def fast_sample(sched, x_T):
        g = torch.Generator().manual_seed(1)
        if kind == "ddim":
            return ddim_sample(
                denoise, sched, x_T, prediction_type=ptype, eta=knob, clip_sample_range=clip, generator=g
            )
        return ddpm_sample(
            denoise, sched, x_T, prediction_type=ptype, variance=knob, clip_sample_range=clip, generator=g
        )

    _, ref = _fast_and_reference(kind, knob, ptype, clip)
    stochastic = kind == "ddpm" or knob > 0
    for beta_schedule, n, spacing in SCHEDULES:
        sched = NoiseSchedule.make(beta_schedule, T).for_inference(n, spacing)
        x_T = torch.randn((4, 16, 2), generator=torch.Generator().manual_seed(0))
        expected = _reference_sample(ref, sched, denoise, x_T.double(), torch.Generator().manual_seed(1), stochastic)
        torch.testing.assert_close(fast_sample(sched, x_T.double()), expected, rtol=1e-10, atol=1e-10)
        exact = _reference_sample(
            ref, sched, denoise, x_T.double(), torch.Generator().manual_seed(1), stochastic, torch.float32
        )  # float32 draws, as the float32 chain makes them
        torch.testing.assert_close(fast_sample(sched, x_T).double(), exact, rtol=5e-5, atol=5e-5)


def test_step_coefficients_are_computed_once_per_schedule_and_setting():
    sched = NoiseSchedule.make("squaredcos_cap_v2", T).for_inference(10, "trailing")
    first = ddim_steps(sched, PredictionType.SAMPLE, 0.0, True)
    assert ddim_steps(sched, PredictionType.SAMPLE, 0.0, True) is first
    assert ddim_steps(sched, PredictionType.SAMPLE, 0.5, True) is not first
    assert ddpm_steps(sched, PredictionType.SAMPLE, DdpmVariance.BETA, True) is not first
    assert len(first) == len(sched) and first[0].sigma == 0.0  # no noise into the last step
