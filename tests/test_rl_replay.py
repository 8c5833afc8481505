"""The replay buffer never links a transition to the state after a jump, and stores mu consistently.

A recorder between the coupled environment and SB3 logs, for every step, the observation acted
on and the true successor the simulator produced. The buffer SB3 fills must hold exactly these
pairs; at every segment end the successor is not the next stored observation (the jump's
landing state), the transition is a truncation, and the TD target bootstraps from the true
successor.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import dexterity  # noqa: E402, F401
from dexterity.rl.agent import make_agent, make_training_env  # noqa: E402
from dexterity.rl.config import preset  # noqa: E402
from dexterity.rl.coupling import OBSERVATION, PREVIOUS_ACTION, couple  # noqa: E402
from dexterity.rl.restarts import RestartPoint  # noqa: E402
from dexterity.rl.seeding import run_seeds, seed_model, seed_process  # noqa: E402
from dexterity.sim.state import read_state  # noqa: E402

STEPS = 300


class Recorder(gym.Wrapper):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.acted_on, self.successors, self.truncated, self.terminated = [], [], [], []
        self._last = None

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        self._last = observation
        return observation, info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.acted_on.append(self._last)
        self.successors.append(observation)
        self.truncated.append(truncated)
        self.terminated.append(terminated)
        self._last = observation
        return observation, reward, terminated, truncated, info


def _points() -> list[RestartPoint]:
    env = gym.make("PenSpin-v0").unwrapped
    env.reset(seed=1)
    out = []
    for t in range(20):
        action = np.random.default_rng(t).uniform(-1, 1, 20)
        env.step(action)
        out.append(RestartPoint(read_state(env.model, env.data), action, f"synthetic[{t}]"))
    return out


@pytest.fixture(scope="module")
def collected():
    config = preset("tiny", segment_length=5, p_demo=0.5, p_reset=0.3, decay=1.0, learning_starts=50)
    recorder = Recorder(make_training_env("PenSpin-v0", config, _points()))
    seeds = run_seeds(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as train() does: tiny networks only lose by threading
    try:
        seed_process(seeds)
        model = make_agent(recorder, config)
        seed_model(model, seeds)
        model.learn(STEPS, log_interval=None)
    finally:
        torch.set_num_threads(threads)
    return model, recorder


def _stacked(observations: list[dict[str, np.ndarray]], key: str) -> np.ndarray:
    return np.stack([o[key] for o in observations])


def test_buffer_holds_each_step_and_its_true_successor(collected):
    model, recorder = collected
    buffer = model.replay_buffer
    assert not buffer.optimize_memory_usage and buffer.pos == STEPS
    for key in (OBSERVATION, PREVIOUS_ACTION):
        np.testing.assert_array_equal(buffer.observations[key][:STEPS, 0], _stacked(recorder.acted_on, key))
        np.testing.assert_array_equal(buffer.next_observations[key][:STEPS, 0], _stacked(recorder.successors, key))


def test_no_transition_is_linked_across_a_jump(collected):
    model, recorder = collected
    buffer = model.replay_buffer
    obs = buffer.observations[OBSERVATION][:STEPS, 0]
    nxt = buffer.next_observations[OBSERVATION][:STEPS, 0]
    dones, timeouts = buffer.dones[:STEPS, 0], buffer.timeouts[:STEPS, 0]
    ends = np.flatnonzero(np.array(recorder.truncated))
    assert len(ends) >= STEPS // 5 - 1 and not any(recorder.terminated)
    np.testing.assert_array_equal(dones, np.array(recorder.truncated, dtype=np.float32))
    np.testing.assert_array_equal(timeouts, dones)
    jumps = [i for i in ends[:-1] if not np.array_equal(nxt[i], obs[i + 1])]
    assert len(jumps) > len(ends) // 3  # demo and reset segments land elsewhere
    inside = np.flatnonzero(dones[:-1] == 0)
    np.testing.assert_array_equal(nxt[inside], obs[inside + 1])  # within a segment, steps chain
    # what the TD target sees: truncations are bootstrapped (done 0), from the true successor
    samples = buffer._get_samples(np.arange(STEPS))
    np.testing.assert_array_equal(samples.dones.numpy().ravel(), np.zeros(STEPS))
    np.testing.assert_array_equal(samples.next_observations[OBSERVATION].numpy(), nxt)


def test_stored_mu_recouples_to_the_executed_action(collected):
    model, _ = collected
    buffer = model.replay_buffer
    mu = torch.from_numpy(buffer.actions[:STEPS, 0])
    previous = torch.from_numpy(buffer.observations[PREVIOUS_ACTION][:STEPS, 0])
    executed = buffer.next_observations[PREVIOUS_ACTION][:STEPS, 0]
    np.testing.assert_array_equal(couple(mu, previous, model.policy.beta).numpy(), executed)
    assert np.abs(buffer.actions[:STEPS]).max() <= 1.0
