"""Elementwise ``exp``, ``log``, ``arccos``, ``arcsin``, ``arctan2`` and ``power`` with the same last bits on
every CPU.

On a CPU with AVX-512, numpy 2 computes these float64 functions with its own vector kernels; on
any other it calls the C library. The two disagree in the last bit on a share of inputs. Rewards,
rotations, the coloured noise's spectrum and the planner's scores are built from them, and a plan
ranks its rollouts by those scores: one bit reorders two rollouts whose scores differ only in it
(two copies of an elite perturbed only in the hand that does not yet touch the object), the other
rollout's actions are executed, and the rest of the episode differs. `icem+log_reward_weight=0.1`
at 0.5 M on EggHandOver-v0 seed 0 solved the hand-over on an AVX-512 machine and not on the AVX2
machine that planned the committed file (``results/frontier/screen-rules.md``, session 27).

These call the C library through Python's :mod:`math` on every CPU, which is what numpy does
without AVX-512, so a demonstration planned on any x86-64 machine is planned again bit for bit on
any other (``tests/test_portable.py`` plans a committed file's first step). Not numpy's own
kernels because they cannot be chosen per call (``NPY_DISABLE_CPU_FEATURES`` acts only before numpy
is imported). The price is a Python call per element, about 0.1 us: a plan's scores need a few
thousand per iteration, against a second of physics.

Where the C library raises (overflow, a pole, an argument outside the domain), the result is
numpy's (``inf``, ``-inf``, ``nan``), which is exact and so the same on every CPU; no warning is
raised for them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def _elementwise(scalar: Callable[..., float], vector: np.ufunc) -> Callable[..., np.ndarray]:
    def special(*args: float) -> float:
        try:
            return scalar(*args)
        except (OverflowError, ValueError):
            with np.errstate(all="ignore"):
                return float(vector(*args))

    ufunc = np.frompyfunc(special, vector.nin, 1)

    def apply(*arrays: np.ndarray | float) -> np.ndarray:
        with np.errstate(all="ignore"):  # the specials' flags, raised by the numpy calls that made them
            result = ufunc(*(np.asarray(a, dtype=np.float64) for a in arrays))
        return np.asarray(result, dtype=np.float64)[()]  # a scalar's result is a scalar, as numpy's

    apply.__name__ = apply.__qualname__ = vector.__name__
    apply.__doc__ = f"``np.{vector.__name__}`` of float64 arrays by the C library's ``{scalar.__name__}``, on any CPU."
    return apply


exp = _elementwise(math.exp, np.exp)
log = _elementwise(math.log, np.log)
arccos = _elementwise(math.acos, np.arccos)
arcsin = _elementwise(math.asin, np.arcsin)
arctan2 = _elementwise(math.atan2, np.arctan2)
power = _elementwise(math.pow, np.power)
