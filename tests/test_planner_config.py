"""Planner configuration: presets, ablations, schedule and rejected settings."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from dexterity.planning.config import PAPER, PRESETS, PlannerConfig, preset


def differences(a: PlannerConfig, b: PlannerConfig) -> set[str]:
    return {f.name for f in dataclasses.fields(a) if f.compare and getattr(a, f.name) != getattr(b, f.name)}


def test_paper_hyperparameters():
    assert (PAPER.horizon, PAPER.iterations, PAPER.population, PAPER.elite_frac) == (20, 20, 1000, 0.05)
    assert (PAPER.beta, PAPER.sigma_init, PAPER.sigma_noise, PAPER.noise_frac) == (0.7, 0.9, 0.3, 0.3)
    assert PAPER.carry_over and PAPER.carry_frac == 1.0 and PAPER.forget_frac == 0.0
    assert differences(PAPER, preset("paper-era")) == {"iterations", "forget_frac"}
    assert preset("paper-era").iterations == 40 and preset("paper-era").forget_frac == 0.3
    assert (preset("two-egg").iterations, preset("two-egg").population) == (80, 2000)
    assert (preset("pen-spin").iterations, preset("pen-spin").population) == (80, 4000)
    humanoid = preset("humanoid")
    assert (humanoid.horizon, humanoid.iterations, humanoid.population, humanoid.schedule) == (40, 40, 1020, "constant")
    assert humanoid.tau_scaler == 1.02 and humanoid.mask_after_termination


def test_ablations_change_exactly_their_modifications():
    full = preset("ablation-full")
    assert differences(full, PAPER) == set()
    assert differences(preset("ablation-mod12"), full) == {"noise_frac"}  # modification 3 off: dense noise
    assert preset("ablation-mod12").noise_frac == 1.0
    assert differences(preset("ablation-mod1"), full) == {"noise_frac", "carry_over"}  # and no carry-over
    assert differences(preset("mppi"), preset("mppi-kappa20")) == {"kappa"}


def test_every_preset_is_valid_and_named():
    for name, config in PRESETS.items():
        assert config.name == name


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"elite_frac": 0.03}, "does not divide the population 1000"),
        ({"elite_frac": 0.0001}, "keeps no elite"),
        ({"noise_frac": 1.5}, r"noise_frac must lie in \[0, 1\]"),
        ({"forget_frac": -0.1}, r"forget_frac must lie in \[0, 1\]"),
        ({"beta": 0.0}, r"beta must lie in \(0, 1\] \(1.0 turns coupling off\), got 0.0"),
        ({"beta": 1.5}, r"beta must lie in \(0, 1\]"),
        ({"population": 0}, "population must be at least 1"),
        ({"method": "cem"}, "method must be one of topdm, mppi"),
        ({"schedule": "cosine"}, "schedule must be one of linear, constant"),
        ({"carry_frac": 0.5, "population": 1000, "elite_frac": 0.06}, "does not divide the population 500"),
    ],
)
def test_impossible_settings_fail_at_construction(overrides, message):
    with pytest.raises(ValueError, match=message):
        PAPER.with_overrides(**overrides)


def test_misspelt_override_and_unknown_preset():
    with pytest.raises(ValueError, match="unknown planner setting.*horizn"):
        PAPER.with_overrides(horizn=10)
    with pytest.raises(ValueError, match="unknown planner preset 'fast'"):
        preset("fast")


def test_horizon_longer_than_the_episode():
    with pytest.raises(ValueError, match="horizon 20 is longer than the episode"):
        PAPER.check_episode(10)


def test_linear_schedule_of_the_public_code():
    schedule = [PAPER.iterations_at(t, 50) for t in range(50)]
    # y0 = int(2 * (20*50 - 10*50) / 25) = 40: 50 at t = 0, falling by 1.6 per step to 10 at T/2
    assert schedule[0] == 50 and schedule[1] == 48 and schedule[25] == 10
    assert schedule[25:] == [10] * 25
    assert sum(schedule) == pytest.approx(20 * 50, rel=0.05)
    constant = PAPER.with_overrides(schedule="constant")
    assert {constant.iterations_at(t, 50) for t in range(50)} == {20}


def test_overridden_presets_are_named_after_their_overrides():
    assert preset("quick", population=100, horizon=5).name == "quick+horizon=5+population=100"
    assert preset("quick", horizon=5, name="mine").name == "mine"
    assert preset("quick").name == "quick" and preset("quick", horizon=5) == PAPER.with_overrides(
        horizon=5, iterations=8, population=200
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"log_reward_weight": "nan"}, "log_reward_weight must be a finite number, got 'nan'"),  # --set's string
        ({"sigma_noise": float("nan")}, "sigma_noise must be a finite number, got nan"),  # passes every range test
        ({"kappa": float("inf")}, "kappa must be a finite number, got inf"),
        ({"horizon": 2.5}, "horizon must be a whole number, got 2.5"),
        ({"population": True}, "population must be a whole number, got True"),
        ({"carry_over": "false"}, "carry_over must be True or False, got 'false'"),
        ({"beta": None}, "beta must be a finite number, got None"),
        ({"schedule": 3}, "schedule must be a string, got 3"),
    ],
)
def test_a_setting_of_the_wrong_kind_is_named_before_any_range_is_checked(overrides, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        PAPER.with_overrides(**overrides)


def test_numpy_scalars_count_as_the_python_kinds_they_stand_for():
    config = PAPER.with_overrides(horizon=np.int64(10), sigma_noise=np.float64(0.2), carry_over=np.bool_(True))
    assert (config.horizon, config.sigma_noise, config.carry_over) == (10, 0.2, True)
    assert PAPER.with_overrides(sigma_noise=1).sigma_noise == 1  # an int where a float is asked is a number
