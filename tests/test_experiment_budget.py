"""``--budget F``: the paper's settings at 1, every method's steps scaled by F below it."""

from __future__ import annotations

import pytest

from dexterity.experiments.budget import PLANNERS, method_config, rl_steps, td3_config

# Appendix A, by hand: (tau, N_i, N_t) per task
PAPER_SETTINGS = {
    "EggHandOver-v0": (20, 20, 1000),
    "HandManipulatePenFullPaper-v0": (20, 20, 1000),
    "TwoEggCatchUnderArm-v0": (20, 80, 2000),
    "PenSpin-v0": (20, 80, 4000),
}


@pytest.mark.parametrize("env_id", PAPER_SETTINGS)
@pytest.mark.parametrize("method", PLANNERS)
def test_budget_one_is_exactly_the_papers_settings(env_id, method):
    config = method_config(method, env_id, 1.0)
    assert (config.horizon, config.iterations, config.population) == PAPER_SETTINGS[env_id]
    # and the search each figure names (paper section 4.1 and 5.3)
    search = {
        "TOPDM": ("topdm", True, 0.3),
        "MPPI": ("mppi", False, 1.0),
        "MPPI kappa 20": ("mppi", False, 1.0),
        "mod. 1": ("topdm", False, 1.0),
        "mod. 1+2": ("topdm", True, 1.0),
    }[method]
    assert (config.method, config.carry_over, config.noise_frac) == search
    assert config.kappa == (20.0 if method == "MPPI kappa 20" else 1.0)
    assert (config.beta, config.sigma_init, config.sigma_noise, config.elite_frac) == (0.7, 0.9, 0.3, 0.05)


def test_a_fraction_scales_the_simulated_steps_and_nothing_else():
    full = method_config("TOPDM", "EggHandOver-v0", 1.0)
    tenth = method_config("TOPDM", "EggHandOver-v0", 0.1)
    # 50 steps x sum of the schedule (1010 iterations) x 20 steps x 1000 rollouts = 20.2M; a tenth: 100 rollouts
    assert full.nominal_sim_steps(50) == 20_200_000
    assert tenth.population == 100 and tenth.nominal_sim_steps(50) == 2_020_000
    assert tenth.with_overrides(population=1000, name=full.name) == full


def test_below_topdms_smallest_population_its_iterations_shrink_so_every_method_keeps_the_budget():
    # 0.1% of 20.2M = 20,200 steps. TOPDM's smallest population that keeps an elite is 11 (5% of 10
    # rounds to none); with N_i 2 the public code's schedule sums to 5 + 6x4 + 6x3 + 6x2 + 31x1 = 90
    # iterations over 50 steps: 90 x 11 x 20 = 19,800 steps. MPPI's floor is 2 rollouts (40,400
    # steps at N_i 20), so it too comes down by its iterations.
    topdm = method_config("TOPDM", "EggHandOver-v0", 0.001)
    assert (topdm.population, topdm.iterations, topdm.horizon) == (11, 2, 20)
    assert topdm.nominal_sim_steps(50) == 19_800
    mppi = method_config("MPPI kappa 20", "EggHandOver-v0", 0.001)
    assert mppi.population == 2 and mppi.iterations < 20 and mppi.horizon == 20
    assert abs(mppi.nominal_sim_steps(50) - 20_200) <= 0.02 * 20_200


def test_another_preset_gets_the_same_number_of_steps():
    lean = method_config("TOPDM", "EggHandOver-v0", 0.025, topdm_preset="spline")
    assert lean.knots == 5 and abs(lean.nominal_sim_steps(50) - 0.025 * 20_200_000) < 0.05 * 0.025 * 20_200_000


def test_training_steps_are_the_fraction_of_ten_million():
    assert rl_steps(1.0) == 10_000_000 and rl_steps(0.001) == 10_000


@pytest.mark.parametrize("name", ["paper", "paper-no-coupling", "td3-only"])
def test_td3_at_budget_one_is_the_papers_run(name):
    pytest.importorskip("torch")
    from dexterity.rl import td3_preset

    assert td3_config(name, 1.0) == td3_preset(name)
    assert td3_config(name, 1.0).learning_starts == 25_000 and td3_config(name, 1.0).total_steps == 10_000_000


def test_a_short_td3_run_keeps_the_papers_schedule_in_proportion():
    pytest.importorskip("torch")
    short = td3_config("paper", 0.001)
    # 10,000 steps; 25 warm-up steps by the fraction, raised to one batch of 256 so updates can start
    assert (short.total_steps, short.learning_starts, short.batch_size) == (10_000, 256, 256)
    # the paper's restart probabilities end 10M / 15 segments later at 0.999996^666,667 = 0.0695 of
    # their start; the short run's 666 segments must end there too
    assert short.decay ** (10_000 // 15) == pytest.approx(0.999996 ** (10_000_000 // 15), rel=1e-2)
    assert 0.0690 < short.decay ** (10_000 / 15) < 0.0700
    assert short.eval_every == 1_000  # ten evaluations, not two
    assert (short.beta, short.p_demo, short.p_reset, short.hidden_sizes) == (0.7, 0.7, 0.2, (256, 256))


@pytest.mark.parametrize("fraction", [0.0, -0.5, 1.5])
def test_a_budget_outside_zero_to_one_is_refused(fraction):
    with pytest.raises(ValueError, match="fraction of the paper's budget"):
        method_config("TOPDM", "EggHandOver-v0", fraction)
    with pytest.raises(ValueError, match="fraction of the paper's budget"):
        rl_steps(fraction)


def test_unknown_method_is_named():
    with pytest.raises(ValueError, match="unknown planning method 'CEM'"):
        method_config("CEM", "EggHandOver-v0", 0.1)
