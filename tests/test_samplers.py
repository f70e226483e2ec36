"""Samplers against diffusers' schedulers (a test-only oracle) and exactly solvable cases."""

import pytest
import torch

from lerobot_ddpm_head.samplers import DdpmVariance, ddim_sample, ddim_step, ddpm_sample, ddpm_step
from lerobot_ddpm_head.schedule import NoiseSchedule, PredictionType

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
        num_train_timesteps=T, beta_schedule=beta_schedule, prediction_type=ptype, timestep_spacing=spacing,
        variance_type="fixed_small" if variance == "posterior" else "fixed_large",
        clip_sample=clip is not None, clip_sample_range=clip or 1.0,
    )  # fmt: skip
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
        got = ddpm_step(sched, i, x, out, noise, prediction_type=PredictionType(ptype),
                        variance=DdpmVariance(variance), clip_sample_range=clip)  # fmt: skip
        if not (i == 0 and t > 0 and variance == "beta"):
            # (diffusers adds β-noise at a last step that is not t = 0, as with trailing spacing; we never
            # noise the final sample, as in Ho et al.'s Algorithm 2)
            torch.testing.assert_close(got.double(), expected, atol=1e-5, rtol=F32)
        x = expected.float()  # both continue from the same x: float32 rounding must not compound


@pytest.mark.parametrize("beta_schedule", ["linear", "scaled_linear", "squaredcos_cap_v2"])
@pytest.mark.parametrize("ptype", ["epsilon", "sample", "v_prediction"])
@pytest.mark.parametrize("spacing,n", [("leading", 10), ("leading", 7), ("trailing", 10), ("trailing", 4), ("linspace", 100)])
@pytest.mark.parametrize("eta", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("clip", [None, 1.0])
def test_ddim_steps_match_diffusers(beta_schedule, ptype, spacing, n, eta, clip):
    """Every spacing both support: diffusers' DDIM steps from t to t - T//n, which is the visited previous
    step for 'leading', for 'trailing' when n divides T, and for 'linspace' only when n = T."""
    ref = diffusers.DDIMScheduler(
        num_train_timesteps=T, beta_schedule=beta_schedule, prediction_type=ptype, timestep_spacing=spacing,
        clip_sample=clip is not None, clip_sample_range=clip or 1.0,
    )  # fmt: skip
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
        expected = ref.step(out.double(), t, x.double(), eta=eta, variance_noise=variance_noise).prev_sample
        got = ddim_step(sched, i, x, out, noise, prediction_type=PredictionType(ptype), eta=eta, clip_sample_range=clip)
        torch.testing.assert_close(got.double(), expected, atol=1e-5, rtol=F32)
        x = expected.float()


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
