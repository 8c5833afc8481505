"""The portable functions give the C library's bits on any CPU, so a plan made on one machine is made
again on another: checked against Python's math, against this machine with numpy's vector kernels
switched off (``test_preset_regression.py`` plans a committed file's first step, planned without
AVX-512, again)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dexterity import portable

ROOT = Path(__file__).resolve().parents[1]

SCALARS = {
    "exp": math.exp,
    "log": math.log,
    "arccos": math.acos,
    "arcsin": math.asin,
    "arctan2": math.atan2,
    "power": math.pow,
}


def _inputs(name: str, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    if name == "exp":
        return (rng.uniform(-40.0, 5.0, 5000),)
    if name == "log":
        return (rng.uniform(1e-300, 3.0, 5000),)
    if name in ("arccos", "arcsin"):
        return (rng.uniform(-1.0, 1.0, 5000),)
    if name == "arctan2":
        return rng.normal(size=5000), rng.normal(size=5000)
    return rng.uniform(1e-3, 2.0, 5000), rng.uniform(-3.0, 3.0, 5000)


@pytest.mark.parametrize("name", sorted(SCALARS))
def test_each_function_is_the_c_librarys_bit_for_bit(name):
    function, scalar = getattr(portable, name), SCALARS[name]
    arrays = _inputs(name, np.random.default_rng(0))
    expected = np.array([scalar(*map(float, args)) for args in zip(*arrays)])
    got = function(*arrays)
    assert got.dtype == np.float64 and got.shape == arrays[0].shape
    assert got.tobytes() == expected.tobytes()
    assert np.allclose(got, getattr(np, name)(*arrays), rtol=1e-15, atol=0)  # numpy's within a rounding


def test_the_c_librarys_errors_become_numpys_special_values_without_a_warning():
    with np.errstate(all="raise"):
        assert np.array_equal(portable.exp(np.array([1000.0, -np.inf, np.inf])), [np.inf, 0.0, np.inf])
        assert np.array_equal(portable.log(np.array([0.0, np.inf])), [-np.inf, np.inf])
        assert np.isnan(portable.log(-1.0)) and np.isnan(portable.arccos(1.5)) and np.isnan(portable.arcsin(-2.0))
        assert portable.power(0.0, -1.25) == np.inf and np.isnan(portable.power(-2.0, 0.5))
        assert np.isnan(portable.exp(np.nan)) and np.isnan(portable.arctan2(np.nan, 1.0))


def test_shapes_broadcast_and_a_scalar_gives_a_scalar():
    assert portable.power(0.5, np.arange(1.0, 4.0)).tolist() == [0.5, 0.25, 0.125]
    assert portable.arctan2(np.ones((2, 1)), np.ones(3)).shape == (2, 3)
    assert isinstance(portable.exp(0.0), np.float64) and portable.exp(0.0) == 1.0
    assert portable.log(np.empty((0, 4))).shape == (0, 4)


# rewards, rotations, the coloured noise and the planner's scores of a batch, hashed
_PROBE = """
import hashlib, json
import numpy as np
from dexterity.envs.rewards import PoseReward
from dexterity.envs.rotations import quat_from_angle_axis, rotation_distance, twist_and_tilt
from dexterity.planning.planner import log_rewards, step_weights
from dexterity.planning.sampling import coloured_noise

rng = np.random.default_rng(0)
n = 4000
poses = [np.concatenate([rng.normal(scale=0.05, size=(n, 3)),
                         quat_from_angle_axis(rng.uniform(0, np.pi, n), rng.normal(size=(n, 3)))], axis=-1)
         for _ in range(2)]
reward, _ = PoseReward("dense", 20.0, 1.0).evaluate(*poses)
arrays = {
    "reward": reward,
    "rotation": rotation_distance(poses[0][:, 3:], poses[1][:, 3:]),
    "twist_tilt": np.stack(twist_and_tilt(poses[0][:, 3:], poses[1][:, 3:])),
    "noise": coloured_noise(np.random.default_rng(1), (126, 40, 10), 2.5),
    "weights": step_weights(20, 0.9),
    "log_rewards": log_rewards(reward.reshape(400, 10), np.zeros(400, dtype=bool)),
}
print(json.dumps({k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for k, v in arrays.items()}))
"""


def _probe(env: dict[str, str]) -> dict[str, str]:
    done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def test_the_planners_numbers_do_not_change_with_numpys_vector_kernels():
    """Numpy picks its kernels for this CPU when imported; switching off every kernel beyond its
    baseline is how an older CPU runs the same code. Unported numpy calls fail this on AVX-512."""
    from numpy._core import _multiarray_umath as umath

    found = [feature for feature in umath.__cpu_dispatch__ if umath.__cpu_features__.get(feature)]
    if not found:
        pytest.skip("this CPU runs numpy's baseline kernels only: there is nothing to switch off")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    here = _probe({k: v for k, v in env.items() if k != "NPY_DISABLE_CPU_FEATURES"})
    baseline = _probe({**env, "NPY_DISABLE_CPU_FEATURES": " ".join(found)})
    assert here == baseline
