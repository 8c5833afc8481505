"""Checkpoints of a whole training run, and policy files for rollouts.

A checkpoint holds everything the next step depends on: the policy (actor, critics, their
targets and the observation normaliser), both optimisers, SB3's counters and last observation,
the filled part of the replay buffer, the environment (simulator state, the episode kept aside,
segment counters, the segment and reset generators), the process-wide generators (Python,
NumPy, torch) and the action space's, plus the run's metadata (configuration, seed, restart
points' digest, learning curve, throughput). Restoring it into a freshly built model continues
the run bit for bit. What is read from SB3 beyond its public API is read in
:mod:`dexterity.rl.sb3_state`; the two wrappers are found by type in the environment's wrapper
chain (:func:`dexterity.rl.agent.find_wrapper`).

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

from dexterity.files import atomic_write
from dexterity.rl.agent import find_wrapper, training_env
from dexterity.rl.coupling import ActionCoupling
from dexterity.rl.restart_segments import SegmentRestarts
from dexterity.rl.sb3_state import load_loop_state, load_replay_state, loop_state, replay_state
from dexterity.rl.seeding import random_state, set_random_state

CHECKPOINT_FORMAT = "dexterity-td3-checkpoint"
POLICY_FORMAT = "dexterity-td3-policy"
# version 2: an episode's first action is uncoupled and observed as such ("has_previous_action");
# a version 1 run collected its data under the old rule and cannot continue under the new one.
# A policy file holds only the policy, whose networks did not change, and stays at version 1.
FORMAT_VERSIONS = {CHECKPOINT_FORMAT: 2, POLICY_FORMAT: 1}
OLD_VERSIONS = {
    (CHECKPOINT_FORMAT, 1): " (written before an episode's first action was uncoupled; the run's policy.pt still rolls"
    " out, and continuing it means training again into another out_dir)"
}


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


def _run_state(model: TD3) -> dict[str, Any]:
    env = training_env(model)
    return {
        "algorithm": loop_state(model),
        "replay": replay_state(model.replay_buffer),
        "env": {
            "coupling": find_wrapper(env, ActionCoupling).state_dict(),
            "segments": find_wrapper(env, SegmentRestarts).state_dict(),
        },
        "random": random_state(model),
    }


def save_checkpoint(path: str | os.PathLike, model: TD3, meta: dict[str, Any]) -> Path:
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": FORMAT_VERSIONS[CHECKPOINT_FORMAT],
        "meta": meta,
        "policy": model.policy.state_dict(),
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "run": _map_leaves(_run_state(model), _torch_leaf),
    }
    return atomic_write(path, lambda handle: torch.save(payload, handle))


def save_policy(path: str | os.PathLike, model: TD3, meta: dict[str, Any]) -> Path:
    """Only what a rollout needs: the policy's state dict and the run's metadata."""
    payload = {
        "format": POLICY_FORMAT,
        "version": FORMAT_VERSIONS[POLICY_FORMAT],
        "meta": meta,
        "policy": model.policy.state_dict(),
    }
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
    version = payload.get("version")
    if version != FORMAT_VERSIONS[kind]:
        why = OLD_VERSIONS.get((kind, version), "")
        raise ValueError(f"{path}: {kind} version {version}; this dexterity reads version {FORMAT_VERSIONS[kind]}{why}")
    return payload


def restore_checkpoint(model: TD3, payload: dict[str, Any]) -> None:
    """Load a checkpoint into a model built by :func:`dexterity.rl.agent.make_agent` with the same config."""
    model.policy.load_state_dict(payload["policy"])
    model.actor.optimizer.load_state_dict(payload["actor_optimizer"])
    model.critic.optimizer.load_state_dict(payload["critic_optimizer"])
    run = _map_leaves(payload["run"], _numpy_leaf)
    load_loop_state(model, run["algorithm"])
    load_replay_state(model.replay_buffer, run["replay"])
    env = training_env(model)
    find_wrapper(env, ActionCoupling).load_state_dict(run["env"]["coupling"])
    find_wrapper(env, SegmentRestarts).load_state_dict(run["env"]["segments"])
    set_random_state(model, run["random"])
