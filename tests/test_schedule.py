"""Closed-form identities of the noise schedule and the forward process q(x_t | x_0)."""

import math

import pytest
import torch

from lerobot_ddpm_head.schedule import (
    BetaSchedule,
    NoiseSchedule,
    PredictionType,
    TimestepSpacing,
    make_betas,
    spaced_timesteps,
)

ALL_SCHEDULES = list(BetaSchedule)


@pytest.mark.parametrize("kind", ALL_SCHEDULES)
def test_alphas_cumprod_is_strictly_decreasing_inside_unit_interval(kind):
    s = NoiseSchedule.make(kind, 100)
    ab = s.alphas_cumprod
    assert ab.dtype == torch.float32
    assert bool(((ab > 0) & (ab <= 1)).all())
    assert bool((ab[1:] < ab[:-1]).all())
    # betas of the training schedule are recovered from ᾱ: β_t = 1 - ᾱ_t / ᾱ_{t-1}
    torch.testing.assert_close(s.betas, make_betas(kind, 100).float(), atol=1e-6, rtol=1e-5)


def test_cosine_schedule_matches_its_closed_form():
    T, s_ = 50, 0.008
    ab = NoiseSchedule.make("cosine", T).alphas_cumprod.double()
    f = lambda t: math.cos((t / T + s_) / (1 + s_) * math.pi / 2) ** 2  # noqa: E731
    expected = torch.tensor([f(t + 1) / f(0) for t in range(T)], dtype=torch.float64)
    # ᾱ_t = f(t)/f(0) except where the 0.999 cap on β bites (only the very last step)
    torch.testing.assert_close(ab[:-1], expected[:-1], atol=1e-6, rtol=1e-5)


def test_q_sample_has_the_closed_form_mean_and_variance():
    s = NoiseSchedule.make("linear", 100)
    torch.manual_seed(0)
    x0 = torch.tensor([0.7, -0.3, 1.0])
    for step in (0, 30, 99):
        n = 200_000
        i = torch.full((n,), step)
        xt = s.q_sample(x0.expand(n, 3), i, torch.randn(n, 3))
        ab = float(s.alphas_cumprod[step])
        torch.testing.assert_close(xt.mean(0), math.sqrt(ab) * x0, atol=6e-3, rtol=0)
        torch.testing.assert_close(xt.var(0), torch.full((3,), 1 - ab), atol=6e-3, rtol=0)


@pytest.mark.parametrize("ptype", list(PredictionType))
def test_split_inverts_the_training_target(ptype):
    s = NoiseSchedule.make("squaredcos_cap_v2", 100)
    x0, eps = torch.randn(16, 8, 2), torch.randn(16, 8, 2)
    i = torch.randint(0, 100, (16,))
    xt = s.q_sample(x0, i, eps)
    pred_x0, pred_eps = s.split(s.training_target(x0, eps, i, ptype), xt, i, ptype)
    # the last cosine step has ᾱ ≈ 0, where x_0 from ε is ill-conditioned: compare in float64-ish tolerance
    ok = s.alphas_cumprod[i] > 1e-3
    torch.testing.assert_close(pred_x0[ok], x0[ok], atol=2e-3, rtol=1e-3)
    torch.testing.assert_close(pred_eps, eps, atol=2e-3, rtol=1e-3)


def test_score_is_minus_eps_over_sigma_and_round_trips():
    s = NoiseSchedule.make("linear", 100)
    eps, i = torch.randn(4, 3), torch.tensor([0, 10, 50, 99])
    score = s.score(eps, i)
    torch.testing.assert_close(score, -eps / s.sqrt_one_minus_alphas_cumprod[i][:, None])
    torch.testing.assert_close(s.eps_from_score(score, i), eps)


@pytest.mark.parametrize("spacing", list(TimestepSpacing))
@pytest.mark.parametrize("n", [1, 2, 5, 10, 33, 100])
def test_respacing_keeps_alphas_cumprod_at_the_kept_steps(spacing, n):
    full = NoiseSchedule.make("squaredcos_cap_v2", 100)
    keep = spaced_timesteps(100, n, spacing)
    assert len(keep) == n and bool((keep[1:] > keep[:-1]).all()) and 0 <= int(keep[0]) and int(keep[-1]) <= 99
    sub = full.respace(keep)
    torch.testing.assert_close(sub.alphas_cumprod, full.alphas_cumprod[keep])
    assert sub.timesteps.tolist() == keep.tolist()
    # the respaced chain composes to the same marginals: prod of respaced alphas = ᾱ at the kept steps
    torch.testing.assert_close(torch.cumprod(sub.alphas.double(), 0).float(), sub.alphas_cumprod, atol=1e-6, rtol=1e-5)


def test_trailing_spacing_starts_at_the_noisiest_step():
    assert spaced_timesteps(100, 10, TimestepSpacing.TRAILING).tolist()[-1] == 99
    assert spaced_timesteps(100, 10, TimestepSpacing.LEADING).tolist() == list(range(0, 100, 10))


@pytest.mark.parametrize("T", [100, 1000])
@pytest.mark.parametrize("spacing", list(TimestepSpacing))
def test_every_step_count_gives_n_distinct_increasing_steps_inside_the_training_range(spacing, T):
    """Every 1 <= n <= T, including the n where a float arange(T, 0, -T/n) yields n + 1 values (T = 100:
    n = 29, 31, 58, 62, 97), which used to crash the default 'trailing' sampler."""
    for n in range(1, T + 1):
        t = spaced_timesteps(T, n, spacing)
        assert t.dtype == torch.long and t.shape == (n,), (n, t)
        assert int(t[0]) >= 0 and int(t[-1]) <= T - 1, (n, t)
        assert bool((t[1:] > t[:-1]).all()), (n, t)
        if spacing is TimestepSpacing.TRAILING:
            assert int(t[-1]) == T - 1, n
        if spacing is TimestepSpacing.LINSPACE:
            assert int(t[0]) == 0 and (n == 1 or int(t[-1]) == T - 1), n


@pytest.mark.parametrize("n", [29, 31, 58, 62, 97])
def test_the_default_sampler_runs_at_step_counts_a_float_arange_got_wrong(n):
    sched = NoiseSchedule.make("squaredcos_cap_v2", 100).for_inference(n, "trailing")
    assert len(sched) == n and int(sched.timesteps[-1]) == 99 and int(sched.timesteps[0]) >= 0


def test_spacings_round_exact_halves_to_even():
    # 'trailing', T = 100, n = 8: j·T/n = 12.5, 25, 37.5, 50, 62.5, 75, 87.5, 100 -> 12, 25, 38, 50, 62, ... - 1
    assert spaced_timesteps(100, 8, TimestepSpacing.TRAILING).tolist() == [11, 24, 37, 49, 61, 74, 87, 99]
    # 'linspace', T = 100, n = 3: 0, 49.5, 99 -> 0, 50, 99
    assert spaced_timesteps(100, 3, TimestepSpacing.LINSPACE).tolist() == [0, 50, 99]


def test_respacing_composes():
    full = NoiseSchedule.make("linear", 100)
    twice = full.respace(torch.arange(0, 100, 2)).respace(torch.arange(0, 50, 5))
    once = full.respace(torch.arange(0, 100, 10))
    torch.testing.assert_close(twice.alphas_cumprod, once.alphas_cumprod)
    assert twice.timesteps.tolist() == once.timesteps.tolist()


def test_bad_names_and_steps_give_errors_that_name_the_fix():
    with pytest.raises(
        ValueError,
        match="^`beta_schedule`='cosin' is not a known noise schedule; use one of .*'squaredcos_cap_v2'.*'cosine'",
    ):
        BetaSchedule.parse("cosin")
    with pytest.raises(
        ValueError, match="^`prediction_type`='eps' is not a known prediction target; use one of 'epsilon'"
    ):
        PredictionType.parse("eps")
    with pytest.raises(ValueError, match="^`timestep_spacing`='even' is not a known spacing; use one of 'leading'"):
        TimestepSpacing.parse("even")
    with pytest.raises(ValueError, match="num_inference_steps=101 must be between 1 and num_train_timesteps=100"):
        spaced_timesteps(100, 101, TimestepSpacing.LEADING)


def test_the_cosine_alias_parses_to_squaredcos_cap_v2_and_members_parse_to_themselves():
    assert BetaSchedule.parse("cosine") is BetaSchedule.SQUAREDCOS_CAP_V2
    assert BetaSchedule("cosine") is BetaSchedule.SQUAREDCOS_CAP_V2  # the alias resolves in Enum lookup too
    for enum_cls in (BetaSchedule, PredictionType, TimestepSpacing):
        assert all(enum_cls.parse(m.value) is m for m in enum_cls)


@pytest.mark.parametrize("bad", [None, 3, ["linear"], "Linear", ""])
def test_a_value_of_any_type_is_refused_with_a_one_line_value_error_naming_the_field(bad):
    with pytest.raises(ValueError) as info:
        BetaSchedule.parse(bad)
    message = str(info.value)
    assert message.startswith(f"`beta_schedule`={bad!r} is not a known") and "\n" not in message
    with pytest.raises(ValueError, match="^`my_field`="):
        BetaSchedule.parse(bad, field="my_field")
