"""Coloured noise and knot interpolation against their definitions, computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from dexterity.planning.sampling import INTERPOLATIONS, coloured_noise, interpolation_matrix, shift_matrix


@pytest.mark.parametrize("length", [1, 2, 5, 8, 20])
def test_exponent_zero_is_white_unit_noise(length):
    x = coloured_noise(np.random.default_rng(0), (100_000, length), 0.0)
    # white: every entry N(0, 1), no correlation between steps (sampling error ~ 1/sqrt(1e5))
    np.testing.assert_allclose(np.cov(x.T).reshape(length, length), np.eye(length), atol=0.02)
    assert abs(np.mean(x)) < 0.01


@pytest.mark.parametrize("exponent", [1.0, 2.0, 3.0])
def test_coloured_noise_has_unit_variance_and_the_power_law_spectrum(exponent):
    length = 64
    x = coloured_noise(np.random.default_rng(1), (20_000, length), exponent)
    np.testing.assert_allclose(x.var(axis=0), 1.0, rtol=0.05)
    power = np.mean(np.abs(np.fft.rfft(x, axis=-1)) ** 2, axis=0)
    frequencies = np.fft.rfftfreq(length)
    # the slope of log power against log frequency (Nyquist left out) is -exponent
    slope = np.polyfit(np.log(frequencies[1:-1]), np.log(power[1:-1]), 1)[0]
    assert slope == pytest.approx(-exponent, abs=0.05)
    # smoother as the exponent grows: neighbouring steps correlate
    assert np.mean(x[:, 1:] * x[:, :-1]) > 0.3


def test_coloured_noise_is_reproducible_from_the_generator():
    a = coloured_noise(np.random.default_rng(5), (3, 4, 10), 2.5)
    b = coloured_noise(np.random.default_rng(5), (3, 4, 10), 2.5)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kind", INTERPOLATIONS)
def test_one_knot_per_step_is_the_identity(kind):
    np.testing.assert_array_equal(interpolation_matrix(7, 7, kind), np.eye(7))
    shift, beyond = shift_matrix(7, 7, kind)
    np.testing.assert_array_equal(shift[:-1], np.eye(7)[1:])  # TOPDM's shift by one step
    np.testing.assert_array_equal(beyond, [False] * 6 + [True])


def test_zero_and_linear_interpolation_by_hand():
    # knots at steps 0, 2, 4 of a 5-step horizon
    np.testing.assert_array_equal(
        interpolation_matrix(3, 5, "zero"), [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1]]
    )
    np.testing.assert_allclose(
        interpolation_matrix(3, 5, "linear"), [[1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0.5], [0, 0, 1]]
    )


def test_cubic_passes_through_the_knots_and_reproduces_lines():
    matrix = interpolation_matrix(5, 17, "cubic")
    np.testing.assert_allclose(matrix[::4], np.eye(5), atol=1e-12)  # knots at steps 0, 4, 8, 12, 16
    line = 3.0 - 0.5 * np.arange(5)  # a straight line through the knots stays straight
    np.testing.assert_allclose(matrix @ line, 3.0 - 0.5 * np.arange(17) / 4, atol=1e-12)
    np.testing.assert_allclose(matrix.sum(axis=1), 1.0, atol=1e-12)


def test_shift_samples_the_curve_one_step_later():
    linear, beyond = shift_matrix(3, 5, "linear")  # knots at 0, 2, 4 move to 1, 3, (5: past the horizon)
    np.testing.assert_allclose(linear[:2], [[0.5, 0.5, 0], [0, 0.5, 0.5]])
    np.testing.assert_array_equal(beyond, [False, False, True])
