"""How a planner draws action sequences: time-correlated noise and knot (spline) parameterisations.

Both are the sample-efficiency ideas of sampling MPC after 2021 that fit TOPDM's elite
duplication: iCEM's power-law ("coloured") noise (Pinneri et al. 2020) makes perturbations smooth
in time, so a population explores throws and swings instead of jitter; a knot parameterisation
(MuJoCo MPC, DIAL-MPC, Judo) lets a long horizon be searched with a few decision variables per
action dimension. Both are written here in plain numpy rather than taken from ``colorednoise`` or
``scipy.interpolate``: each is a dozen lines, must draw from the planner's own seeded generator
in a fixed order (checkpoints resume bit-for-bit), and would otherwise add a dependency to the
light environment install.
"""

from __future__ import annotations

import numpy as np

from dexterity import portable

INTERPOLATIONS = ("zero", "linear", "cubic")


def coloured_noise(rng: np.random.Generator, shape: tuple[int, ...], exponent: float) -> np.ndarray:
    """Unit-variance Gaussian noise with power spectrum ``1 / f**exponent`` along the last axis.

    ``exponent`` 0 is white noise (each entry i.i.d. N(0, 1)); 1 pink; 2 Brownian-like. The
    frequency-domain construction of Timmer & Koenig (1995), as iCEM uses it: the zero frequency
    takes the lowest nonzero frequency's scale, so the mean is not dominated by an infinite term.
    """
    length = shape[-1]
    frequencies = np.fft.rfftfreq(length)
    frequencies[0] = frequencies[1] if length > 1 else 1.0
    scale = portable.power(frequencies, -exponent / 2.0)
    real = rng.standard_normal((*shape[:-1], len(frequencies))) * scale
    imaginary = rng.standard_normal((*shape[:-1], len(frequencies))) * scale
    # the zero frequency (and, for even lengths, the Nyquist one) is real: its real part carries
    # both parts' variance, so every output entry has the same variance
    real_only = [0, length // 2] if length % 2 == 0 else [0]
    imaginary[..., real_only] = 0.0
    real[..., real_only] *= np.sqrt(2.0)
    interior = np.ones(len(frequencies), dtype=bool)
    interior[real_only] = False
    variance = (2.0 * np.sum(scale[real_only] ** 2) + 4.0 * np.sum(scale[interior] ** 2)) / length**2
    return np.fft.irfft(real + 1j * imaginary, n=length, axis=-1) / np.sqrt(variance)


def knot_times(knots: int, horizon: int) -> np.ndarray:
    """Control steps at which the knots sit: evenly from the first to the last step of the horizon."""
    return np.linspace(0.0, horizon - 1, knots) if knots > 1 else np.zeros(1)


def interpolation_matrix(knots: int, horizon: int, kind: str) -> np.ndarray:
    """``(horizon, knots)`` matrix ``M`` with ``actions = M @ knot_values``.

    ``zero`` holds each knot until the next; ``linear`` joins them with lines; ``cubic`` is the
    cubic Hermite spline with finite-difference slopes (MuJoCo MPC's). With one knot per step every
    kind is the identity: the per-step parameterisation.
    """
    return _basis(knots, horizon, kind, np.arange(horizon, dtype=np.float64))


def shift_matrix(knots: int, horizon: int, kind: str, by: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The knots of a plan made ``by`` control steps later: ``(S, beyond)`` with ``new = S @ old``.

    Each new knot takes the old curve's value ``by`` steps later in time (MuJoCo MPC resamples its
    spline the same way); ``beyond`` marks knots whose time lies past the old horizon, which get
    fresh values instead. With one knot per step this is TOPDM's shift by one, the last step fresh.
    """
    times = knot_times(knots, horizon) + float(by)
    return _basis(knots, horizon, kind, times), times > horizon - 1


def _basis(knots: int, horizon: int, kind: str, query: np.ndarray) -> np.ndarray:
    if kind not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {kind!r}")
    times = knot_times(knots, horizon)
    matrix = np.zeros((len(query), knots))
    if knots == 1:
        matrix[:] = 1.0
        return matrix
    spacing = times[1] - times[0]
    position = (np.clip(query, times[0], times[-1]) - times[0]) / spacing
    left = np.minimum(np.floor(position + 1e-9).astype(int), knots - 2)
    u = np.clip(position - left, 0.0, 1.0)
    rows = np.arange(len(query))
    if kind == "zero":
        matrix[rows, np.where(u >= 1.0 - 1e-9, left + 1, left)] = 1.0
    elif kind == "linear":
        matrix[rows, left] = 1.0 - u
        matrix[rows, left + 1] += u
    else:
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        matrix[rows, left] += h00
        matrix[rows, left + 1] += h01
        for tangent_weight, knot in ((h10, left), (h11, left + 1)):
            # slope at a knot, in knot units: central difference inside, one-sided at the ends
            before, after = np.maximum(knot - 1, 0), np.minimum(knot + 1, knots - 1)
            span = (after - before).astype(np.float64)
            np.add.at(matrix, (rows, after), tangent_weight / span)
            np.add.at(matrix, (rows, before), -tangent_weight / span)
    return matrix
