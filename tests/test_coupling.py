"""The one coupling rule of the planner and the RL agent, against hand computations."""

from __future__ import annotations

import re

import numpy as np
import pytest

from dexterity.coupling import check_beta, couple, couple_sequence


def test_one_step_with_and_without_a_previous_action():
    mu, previous = np.array([1.0, -1.0, 0.5]), np.array([0.0, 1.0, 0.5])
    # 0.7 * 1 + 0.3 * 0, 0.7 * -1 + 0.3 * 1, 0.7 * 0.5 + 0.3 * 0.5
    np.testing.assert_allclose(couple(mu, previous, True, 0.7), [0.7, -0.4, 0.5], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(couple(mu, previous, False, 0.7), mu)  # the first action: a_0 = mu_0
    np.testing.assert_array_equal(couple(mu, previous, True, 1.0), mu)  # beta 1 turns coupling off


def test_the_flag_is_per_row_and_explicit():
    mu = np.array([[1.0, -1.0], [1.0, -1.0], [0.5, 0.5]])
    previous = np.array([[0.5, 0.5], [0.5, 0.5], [0.0, 0.0]])
    out = couple(mu, previous, np.array([True, False, True]), 0.7)
    np.testing.assert_allclose(out[0], [0.7 + 0.15, -0.7 + 0.15], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out[1], mu[1])
    # an all-zero previous action that exists is coupled to: 0.7 * mu, not mu
    np.testing.assert_allclose(out[2], [0.35, 0.35], rtol=0, atol=1e-15)


def test_a_sequence_starts_from_its_previous_action_or_uncoupled():
    means = np.array([[[1.0], [0.0], [-1.0]], [[1.0], [0.0], [-1.0]]])
    previous = np.array([[0.5], [0.5]])
    actions = couple_sequence(means, previous, np.array([True, False]), 0.7)
    first = 0.7 * 1.0 + 0.3 * 0.5  # 0.85
    np.testing.assert_allclose(actions[0, :, 0], [first, 0.3 * first, -0.7 + 0.09 * first], rtol=0, atol=1e-15)
    # without a previous action: a_0 = mu_0 = 1, a_1 = 0.3, a_2 = -0.7 + 0.09
    np.testing.assert_allclose(actions[1, :, 0], [1.0, 0.3, -0.61], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(couple_sequence(means, previous, np.array([True, True]), 1.0), means)


def test_the_input_is_not_aliased():
    mu = np.array([0.25, -0.5], np.float32)
    out = couple(mu, np.zeros(2, np.float32), False, 0.7)
    out[0] = 9.0
    assert mu[0] == np.float32(0.25) and out.dtype == np.float32


@pytest.mark.parametrize("beta", [0.0, -0.1, 1.5])
def test_beta_outside_zero_one_is_refused(beta):
    message = re.escape(f"beta must lie in (0, 1] (1.0 turns coupling off), got {beta}")
    with pytest.raises(ValueError, match=message):
        check_beta(beta)
    with pytest.raises(ValueError, match=message):
        couple(np.zeros(2), np.zeros(2), True, beta)
    with pytest.raises(ValueError, match=message):
        couple_sequence(np.zeros((1, 2, 2)), np.zeros((1, 2)), np.array([True]), beta)


def test_the_planner_couples_exactly_the_rows_flagged_as_having_a_previous_action():
    from dexterity.planning.planner import couple as planner_couple

    means = np.array([[[1.0, 1.0]], [[1.0, 1.0]], [[1.0, 1.0]]])
    previous = np.array([[0.0, 0.5], [0.0, 0.0], [0.0, 0.0]])
    # the second row executed an all-zero action and is coupled to it; the third was forgotten
    actions = planner_couple(means, previous, np.array([True, True, False]), 0.7)
    np.testing.assert_allclose(actions[0, 0], [0.7, 0.7 + 0.15], rtol=0, atol=1e-15)
    np.testing.assert_allclose(actions[1, 0], [0.7, 0.7], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(actions[2, 0], [1.0, 1.0])
