"""Checkpoints of a whole training run, and policy files for rollouts.

A checkpoint holds everything the next step depends on: the policy (actor, critics, their
targets and the observation normaliser), both optimisers, SB3's counters and last observation,
the filled part of the replay buffer, the environment (simulator state, the episode kept aside,
segment counters, the segment and reset generators), the process-wide generators (Python,
NumPy, torch) and the action space's, plus the run's metadata (configuration, seed, restart
points' digest, learning curve, throughput). Restoring it into a freshly built model continues
the run bit for bit.

Files are written atomically and contain only tensors and plain Python values: they load with
``torch.load(weights_only=True)``, which never runs code from the file.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import DictReplayBuffer

from dexterity.files import atomic_write
from dexterity.rl.agent import training_env
from dexterity.rl.seeding import random_state, set_random_state

CHECKPOINT_FORMAT = "dexterity-td3-checkpoint"
POLICY_FORMAT = "dexterity-td3-policy"
FORMAT_VERSION = 1
_BUFFER_ARRAYS = ("actions", "rewards", "dones", "timeouts")


def _map_leaves(tree: Any, leaf: Callable[[Any], Any]) -> Any:
    """``leaf`` applied to everything inside nested dicts, lists and tuples."""
    if isinstance(tree, dict):
        return {key: _map_leaves(value, leaf) for key, value in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(_map_leaves(value, leaf) for value in tree)
    return leaf(tree)


def _torch_leaf(value: Any) -> Any:
    """NumPy arrays as tensors, NumPy scalars as Python numbers (what ``weights_only`` loads)."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    return value.item() if isinstance(value, np.generic) else value


def _numpy_leaf(value: Any) -> Any:
    return value.numpy() if isinstance(value, torch.Tensor) else value


def _replay_state(buffer: DictReplayBuffer) -> dict[str, Any]:
    filled = buffer.buffer_size if buffer.full else buffer.pos
    return {
        "capacity": buffer.buffer_size,
        "pos": buffer.pos,
        "full": buffer.full,
        "observations": {key: value[:filled] for key, value in buffer.observations.items()},
        "next_observations": {key: value[:filled] for key, value in buffer.next_observations.items()},
        **{name: getattr(buffer, name)[:filled] for name in _BUFFER_ARRAYS},
    }


def _load_replay_state(buffer: DictReplayBuffer, state: dict[str, Any]) -> None:
    if state["capacity"] != buffer.buffer_size:
        raise ValueError(
            f"checkpoint replay buffer holds {state['capacity']} transitions, this one {buffer.buffer_size}"
        )
    for field in ("observations", "next_observations"):
        for key, value in state[field].items():
            getattr(buffer, field)[key][: len(value)] = value
    for name in _BUFFER_ARRAYS:
        getattr(buffer, name)[: len(state[name])] = state[name]
    buffer.pos, buffer.full = int(state["pos"]), bool(state["full"])


def _run_state(model: TD3) -> dict[str, Any]:
    env = training_env(model)
    return {
        "algorithm": {
            "num_timesteps": model.num_timesteps,
            "n_updates": model._n_updates,
            "episode_num": model._episode_num,
            "last_obs": {key: value.copy() for key, value in model._last_obs.items()},
            "last_episode_starts": np.array(model._last_episode_starts),
        },
        "replay": _replay_state(model.replay_buffer),
        "env": {"coupling": env.state_dict(), "segments": env.env.state_dict()},
        "random": random_state(model),
    }


def save_checkpoint(path: str | os.PathLike, model: TD3, meta: dict[str, Any]) -> Path:
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": FORMAT_VERSION,
        "meta": meta,
        "policy": model.policy.state_dict(),
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "run": _map_leaves(_run_state(model), _torch_leaf),
    }
    return atomic_write(path, lambda handle: torch.save(payload, handle))


def save_policy(path: str | os.PathLike, model: TD3, meta: dict[str, Any]) -> Path:
    """Only what a rollout needs: the policy's state dict and the run's metadata."""
    payload = {"format": POLICY_FORMAT, "version": FORMAT_VERSION, "meta": meta, "policy": model.policy.state_dict()}
    return atomic_write(path, lambda handle: torch.save(payload, handle))


def read_file(path: str | os.PathLike, formats: tuple[str, ...] = (CHECKPOINT_FORMAT, POLICY_FORMAT)) -> dict[str, Any]:
    """A checkpoint or policy file, validated; ``formats`` restricts which of the two is accepted."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint or policy file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several types for truncated or foreign files
        raise ValueError(f"{path}: not a readable checkpoint (truncated or corrupt?): {error}") from None
    kind = payload.get("format") if isinstance(payload, dict) else None
    if kind not in formats:
        raise ValueError(f"{path}: not a {' or '.join(formats)} file (format {kind!r})")
    if payload.get("version") != FORMAT_VERSION:
        raise ValueError(f"{path}: format version {payload.get('version')}; this dexterity reads {FORMAT_VERSION}")
    return payload


def restore_checkpoint(model: TD3, payload: dict[str, Any]) -> None:
    """Load a checkpoint into a model built by :func:`dexterity.rl.agent.make_agent` with the same config."""
    model.policy.load_state_dict(payload["policy"])
    model.actor.optimizer.load_state_dict(payload["actor_optimizer"])
    model.critic.optimizer.load_state_dict(payload["critic_optimizer"])
    run = _map_leaves(payload["run"], _numpy_leaf)
    algorithm = run["algorithm"]
    model.num_timesteps = int(algorithm["num_timesteps"])
    model._n_updates = int(algorithm["n_updates"])
    model._episode_num = int(algorithm["episode_num"])
    model._last_obs = {key: value.copy() for key, value in algorithm["last_obs"].items()}
    model._last_episode_starts = algorithm["last_episode_starts"].copy()
    _load_replay_state(model.replay_buffer, run["replay"])
    env = training_env(model)
    env.load_state_dict(run["env"]["coupling"])
    env.env.load_state_dict(run["env"]["segments"])
    set_random_state(model, run["random"])
