"""TD3 configuration: the spec's hyperparameters as defaults, the presets, and pinned error texts."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("stable_baselines3")

from dexterity.rl.config import PRESETS, TD3DemoConfig, td3_preset  # noqa: E402


def test_defaults_are_the_spec():
    c = td3_preset("paper")
    assert (c.hidden_sizes, c.learning_rate, c.tau, c.policy_delay, c.batch_size, c.gamma) == (
        (256, 256),
        3e-4,
        0.005,
        2,
        256,
        0.98,
    )
    assert (c.exploration_noise, c.target_policy_noise, c.target_noise_clip) == (0.1, 0.2, 0.5)
    assert (c.learning_starts, c.total_steps, c.buffer_size) == (25_000, 10_000_000, 1_000_000)
    assert (c.beta, c.segment_length, c.p_demo, c.p_reset, c.decay, c.decay_per) == (
        0.7,
        15,
        0.7,
        0.2,
        0.999996,
        "segment",
    )
    assert (c.normaliser_eps, c.normaliser_clip, c.eval_every, c.eval_episodes) == (0.01, 5.0, 5_000, 10)
    assert TD3DemoConfig() == c


def test_presets_differ_from_the_paper_where_their_names_say():
    assert td3_preset("paper-no-coupling") == td3_preset("paper", beta=1.0)
    assert td3_preset("td3-only") == td3_preset("paper", beta=1.0, p_demo=0.0, p_reset=0.0)
    assert not td3_preset("td3-only").uses_demonstrations and td3_preset("paper").uses_demonstrations
    assert td3_preset("paper-text") == td3_preset("paper", p_reset=0.0, decay_per="step")
    assert {"paper", "paper-no-coupling", "td3-only", "tiny"} <= set(PRESETS)
    assert all(name == config.name for name, config in PRESETS.items())


def test_dict_round_trip():
    config = td3_preset("tiny", hidden_sizes=[8, 4])
    assert config.hidden_sizes == (8, 4)
    assert TD3DemoConfig.from_dict(config.to_dict()) == config


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"beta": 0.0}, "beta must lie in (0, 1] (1.0 turns coupling off), got 0.0"),
        ({"beta": 1.5}, "beta must lie in (0, 1]"),
        ({"segment_length": 0}, "segment_length must be at least 1, got 0"),
        ({"p_demo": -0.1}, "p_demo must lie in [0, 1], got -0.1"),
        ({"p_reset": 1.2, "p_demo": 0.0}, "p_reset must lie in [0, 1], got 1.2"),
        ({"p_demo": 0.9, "p_reset": 0.2}, "p_demo + p_reset must be at most 1, got 0.9 + 0.2"),
        ({"decay": 0.0}, "decay must lie in (0, 1], got 0.0"),
        ({"decay_per": "episode"}, "decay_per must be one of segment, step, got 'episode'"),
        ({"gamma": 1.0}, "gamma must lie in [0, 1), got 1.0"),
        ({"batch_size": 10, "buffer_size": 5}, "batch_size 10 is larger than the replay buffer (5)"),
        ({"hidden_sizes": ()}, "hidden_sizes must be one or more positive widths"),
        ({"normaliser_eps": 0}, "normaliser_eps must be positive, got 0"),
        # a wrong kind is named, not met as a TypeError, and NaN does not slip through the ranges
        ({"learning_rate": "nan"}, "learning_rate must be a finite number, got 'nan'"),
        ({"tau": float("nan")}, "tau must be a finite number, got nan"),
        ({"batch_size": 256.0}, "batch_size must be a whole number, got 256.0"),
        ({"hidden_sizes": 256}, "hidden_sizes must be a sequence of whole numbers, got 256"),
        ({"hidden_sizes": (256, 0.5)}, "hidden_sizes must be a sequence of whole numbers, got (256, 0.5)"),
    ],
)
def test_bad_settings_name_the_problem(overrides, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        td3_preset("paper", **overrides)


def test_misspelt_setting_and_unknown_preset():
    with pytest.raises(ValueError, match="unknown TD3 setting\\(s\\) betta; known: .*beta"):
        td3_preset("paper", betta=0.5)
    with pytest.raises(ValueError, match="unknown TD3 preset 'papper'; known: paper, "):
        td3_preset("papper")
