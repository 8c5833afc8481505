"""The running observation normaliser and the definition of a spinning pen."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import dexterity  # noqa: E402, F401
from dexterity.rl.normaliser import ObservationNormaliser  # noqa: E402
from dexterity.rl.spin import SPIN_WINDOW, longest_run, spin_steps, spinning  # noqa: E402


def test_statistics_merge_exactly_in_any_chunking():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, [0.001, 1.0, 50.0], size=(1000, 3))
    one, many = ObservationNormaliser(3), ObservationNormaliser(3)
    one.update(data)
    for chunk in np.array_split(data, 37):
        many.update(chunk)
    for row in data[:5]:
        many.update(row)
    many_data = np.concatenate([data, data[:5]])
    np.testing.assert_allclose(one.mean.numpy(), data.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(many.mean.numpy(), many_data.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(many.std().numpy(), np.maximum(many_data.std(axis=0), 0.01), rtol=1e-10)
    assert one.std()[0] == 0.01  # floored at eps


def test_normalise_and_clip():
    normaliser = ObservationNormaliser(2, eps=0.01, clip=5.0)
    x = torch.tensor([[1.0, -2.0]])
    torch.testing.assert_close(normaliser(x), x)  # no statistics yet: identity
    normaliser.update(np.array([[0.0, 0.0], [2.0, 0.0]]))
    out = normaliser(torch.tensor([[2.0, 0.0], [100.0, -100.0]]))
    torch.testing.assert_close(out, torch.tensor([[1.0, 0.0], [5.0, -5.0]]))


def test_spinning_needs_a_sustained_spin_and_a_pen_in_the_hand():
    steps = 40
    fast, high = np.full(steps, 3.0), np.full(steps, 0.15)
    # the trailing window mean 3 k / 10 reaches 2 rad/s at the 7th step
    assert np.flatnonzero(spinning(fast, high))[0] == 6 and spin_steps(fast, high) == steps - 6
    dropped = high.copy()
    dropped[20:] = -0.19
    assert spin_steps(fast, dropped) == 20 - 6
    rocking = np.tile([5.0, -5.0], steps // 2)
    assert spin_steps(rocking, high) == 0
    assert longest_run([True, False, True, True, False]) == 2 and SPIN_WINDOW == 10


def test_the_authors_demos_spin_for_52_to_107_steps(scdm_data):
    task = gym.make("PenSpin-v0").unwrapped.task
    spin_dof, z_index = task.pen_spin_dof, task.object_qpos[0][2]
    runs = []
    for path in sorted((scdm_data / "penspin_demos").glob("*.npz")):
        record = np.load(path)
        runs.append(spin_steps(record["qvel"][:, spin_dof], record["qpos"][:, z_index]))
    assert (min(runs), max(runs)) == (52, 107)
