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
from dexterity.coupling import couple  # noqa: E402
from dexterity.rl import sb3_state  # noqa: E402
from dexterity.rl.agent import find_wrapper, make_agent, make_training_env, training_env  # noqa: E402
from dexterity.rl.checkpoint import read_file, restore_checkpoint, save_checkpoint  # noqa: E402
from dexterity.rl.config import td3_preset  # noqa: E402
from dexterity.rl.coupling import HAS_PREVIOUS_ACTION, OBSERVATION, PREVIOUS_ACTION, ActionCoupling  # noqa: E402
from dexterity.rl.restart_points import RestartPoint  # noqa: E402
from dexterity.rl.restart_segments import SegmentRestarts  # noqa: E402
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
    config = td3_preset("tiny", segment_length=5, p_demo=0.5, p_reset=0.3, decay=1.0, learning_starts=50)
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
    for key in (OBSERVATION, PREVIOUS_ACTION, HAS_PREVIOUS_ACTION):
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
    has_previous = buffer.observations[HAS_PREVIOUS_ACTION][:STEPS, 0, 0]
    executed = buffer.next_observations[PREVIOUS_ACTION][:STEPS, 0]
    recoupled = couple(mu, previous, torch.from_numpy(has_previous > 0.5), model.policy.beta).numpy()
    np.testing.assert_array_equal(recoupled, executed)
    # fresh resets and new episodes start without a previous action: there, executed is mu itself
    first = has_previous == 0.0
    assert first.sum() >= 5 and set(np.unique(has_previous)) == {0.0, 1.0}
    np.testing.assert_array_equal(executed[first], buffer.actions[:STEPS, 0][first])
    np.testing.assert_array_equal(previous.numpy()[first], 0.0)
    assert np.abs(buffer.actions[:STEPS]).max() <= 1.0


def test_checkpointing_finds_the_wrappers_through_others(collected, tmp_path):
    model, recorder = collected
    env = training_env(model)
    assert env is recorder  # a wrapper outside ActionCoupling, which the checkpoint must see through
    coupling, segments = find_wrapper(env, ActionCoupling), find_wrapper(env, SegmentRestarts)
    assert coupling is recorder.env and segments is coupling.env
    before = segments.state_dict()
    save_checkpoint(tmp_path / "checkpoint.pt", model, {})
    segments.reset()  # move on, then restore
    restore_checkpoint(model, read_file(tmp_path / "checkpoint.pt"))
    after = segments.state_dict()
    assert after["counters"] == before["counters"] and after["rng"] == before["rng"]
    np.testing.assert_array_equal(after["sim"]["state"], before["sim"]["state"])
    with pytest.raises(LookupError, match="no SegmentRestarts in the wrapper chain"):
        find_wrapper(ActionCoupling(gym.make("PenSpin-v0"), 0.7), SegmentRestarts)


def test_the_sb3_internals_a_checkpoint_reads_exist(collected):
    model, _ = collected
    for name in sb3_state.LOOP_ATTRIBUTES:
        assert hasattr(model, name), name
    assert sb3_state.gradient_updates(model) == STEPS - 50  # one update per step after learning_starts
    for name in sb3_state.BUFFER_ARRAYS:
        assert getattr(model.replay_buffer, name).shape[:2] == (model.replay_buffer.buffer_size, 1)
