"""The one place that reads Stable-Baselines3 internals: what a checkpoint needs beyond SB3's API.

SB3's own ``save``/``load`` restart a run's data collection from a fresh reset, with new
counters; continuing a run bit for bit needs the state of its training loop and the filled part
of its replay buffer, which SB3 keeps in attributes with no public accessor. They are read and
written only here:

=========================== ===================================================================
``_n_updates``              gradient updates so far; TD3 updates the actor and the targets on
                            every ``policy_delay``-th one counted from it, so a resumed run must
                            continue the count (throughput also counts updates with it)
``_episode_num``            episodes finished, continued so that logs and SB3's counters agree
``_last_obs``               the observation the next step acts on: collection resumes there
                            instead of resetting the environment
``_last_episode_starts``    whether that observation starts an episode
replay buffer storage       ``observations``, ``next_observations``, ``actions``, ``rewards``,
                            ``dones``, ``timeouts``, ``pos``, ``full`` of ``DictReplayBuffer``:
                            public names, but SB3's storage layout
``_sample_action``          overridden (not read) by :class:`dexterity.rl.her.RandomActionDDPG`:
                            the hook where SB3 draws an exploratory action, the only place the
                            original HER's random-action probability can be added
=========================== ===================================================================

They are SB3 implementation details that can change in any release, which is why pyproject.toml
pins stable-baselines3 to the minor version this code is tested with;
``tests/test_rl_replay.py`` checks that they exist and that a checkpoint round trip restores them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import DictReplayBuffer

LOOP_ATTRIBUTES = ("_n_updates", "_episode_num", "_last_obs", "_last_episode_starts")
BUFFER_ARRAYS = ("actions", "rewards", "dones", "timeouts")


def _require(model: TD3) -> None:
    missing = [name for name in LOOP_ATTRIBUTES if not hasattr(model, name)]
    if missing:
        import stable_baselines3

        raise RuntimeError(
            f"stable-baselines3 {stable_baselines3.__version__} has no TD3 attribute {', '.join(missing)};"
            " dexterity's checkpoints are tested with the version its pyproject.toml pins"
        )


def gradient_updates(model: TD3) -> int:
    """Gradient updates the model has made (SB3's ``_n_updates``)."""
    _require(model)
    return int(model._n_updates)


def loop_state(model: TD3) -> dict[str, Any]:
    """The training loop's counters and the observation the next step acts on."""
    _require(model)
    return {
        "num_timesteps": model.num_timesteps,
        "n_updates": model._n_updates,
        "episode_num": model._episode_num,
        "last_obs": {key: value.copy() for key, value in model._last_obs.items()},
        "last_episode_starts": np.array(model._last_episode_starts),
    }


def load_loop_state(model: TD3, state: dict[str, Any]) -> None:
    _require(model)
    n_envs, spaces = model.get_env().num_envs, model.observation_space.spaces
    last_obs, starts = state["last_obs"], state["last_episode_starts"]
    if set(last_obs) != set(spaces) or np.shape(starts) != (n_envs,):
        raise ValueError(
            f"checkpoint's last observation holds {sorted(last_obs)}, this model observes {sorted(spaces)}"
        )
    for key, space in spaces.items():
        if np.shape(last_obs[key]) != (n_envs, *space.shape):
            raise ValueError(f"checkpoint's last observation {key!r} has shape {np.shape(last_obs[key])}")
    model.num_timesteps = int(state["num_timesteps"])
    model._n_updates = int(state["n_updates"])
    model._episode_num = int(state["episode_num"])
    model._last_obs = {key: value.copy() for key, value in state["last_obs"].items()}
    model._last_episode_starts = state["last_episode_starts"].copy()


def replay_state(buffer: DictReplayBuffer) -> dict[str, Any]:
    """The filled part of the replay buffer and its write position."""
    filled = buffer.buffer_size if buffer.full else buffer.pos
    return {
        "capacity": buffer.buffer_size,
        "pos": buffer.pos,
        "full": buffer.full,
        "observations": {key: value[:filled] for key, value in buffer.observations.items()},
        "next_observations": {key: value[:filled] for key, value in buffer.next_observations.items()},
        **{name: getattr(buffer, name)[:filled] for name in BUFFER_ARRAYS},
    }


def load_replay_state(buffer: DictReplayBuffer, state: dict[str, Any]) -> None:
    if state["capacity"] != buffer.buffer_size:
        raise ValueError(
            f"checkpoint replay buffer holds {state['capacity']} transitions, this one {buffer.buffer_size}"
        )
    pos, full = int(state["pos"]), bool(state["full"])
    filled = buffer.buffer_size if full else pos
    if not 0 <= pos <= buffer.buffer_size:
        raise ValueError(f"checkpoint replay buffer's position {pos} lies outside its {buffer.buffer_size} transitions")
    for field in ("observations", "next_observations"):
        stored, mine = set(state[field]), set(getattr(buffer, field))
        if stored != mine:
            raise ValueError(f"checkpoint replay buffer observes {sorted(stored)}, this one {sorted(mine)}")
    # every array holds exactly the filled transitions, each of the buffer's shape: no broadcasting
    arrays = [(getattr(buffer, name), state[name], name) for name in BUFFER_ARRAYS]
    for field in ("observations", "next_observations"):
        arrays += [(getattr(buffer, field)[key], value, f"{field}[{key!r}]") for key, value in state[field].items()]
    for mine, value, name in arrays:
        if np.shape(value) != (filled, *mine.shape[1:]):
            raise ValueError(
                f"checkpoint replay buffer's {name} has shape {np.shape(value)}, not {(filled, *mine.shape[1:])}"
            )
    for mine, value, _ in arrays:
        mine[:filled] = value
    buffer.pos, buffer.full = pos, full
