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
``torch.load(weights_only=True)``, which never runs code from the file. What loads is validated
before it is used (:func:`read_file`: every part present and of its type, every number finite,
the normaliser's statistics possible; :func:`restore_checkpoint`: every array of the model's
shape), so that a damaged or foreign file raises :class:`CheckpointError` naming it and the part.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import TD3

from dexterity.files import DamagedFileError, atomic_write
from dexterity.rl.agent import find_wrapper, training_env
from dexterity.rl.config import TD3DemoConfig
from dexterity.rl.coupling import ActionCoupling
from dexterity.rl.curves import EvalRecord
from dexterity.rl.restart_segments import SegmentRestarts
from dexterity.rl.sb3_state import load_loop_state, load_replay_state, loop_state, replay_state
from dexterity.rl.seeding import random_state, set_random_state
from dexterity.rl.throughput import Throughput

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


class CheckpointError(DamagedFileError):
    """A checkpoint or policy file that cannot be used: the message names the file and the damaged part."""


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


def _first_line(error: BaseException) -> str:
    """torch's messages run over many lines; the one that says what failed (weights_only's refusal, say)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()] or [type(error).__name__]
    return next((line for line in lines if "WeightsUnpickler error" in line), lines[0])


def read_file(path: str | os.PathLike, formats: tuple[str, ...] = (CHECKPOINT_FORMAT, POLICY_FORMAT)) -> dict[str, Any]:
    """A checkpoint or policy file, validated; ``formats`` restricts which of the two is accepted."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint or policy file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for truncated, corrupt or foreign files
        raise CheckpointError(
            f"{path}: not a readable checkpoint (truncated or corrupt?): {_first_line(error)}"
        ) from None
    kind = payload.get("format") if isinstance(payload, dict) else None
    if not isinstance(kind, str) or kind not in formats:
        raise CheckpointError(f"{path}: not a {' or '.join(formats)} file (format {kind!r})")
    version = payload.get("version")
    if version != FORMAT_VERSIONS[kind]:
        why = OLD_VERSIONS.get((kind, version), "")
        raise CheckpointError(
            f"{path}: {kind} version {version!r}; this dexterity reads version {FORMAT_VERSIONS[kind]}{why}"
        )
    _check_payload(path, payload, kind)
    return payload


# the parts of each file, and of a checkpoint's run state, with the type each must have
_PARTS = {
    POLICY_FORMAT: {"meta": dict, "policy": dict},
    CHECKPOINT_FORMAT: {"meta": dict, "policy": dict, "actor_optimizer": dict, "critic_optimizer": dict, "run": dict},
}
_RUN_PARTS = {"algorithm": dict, "replay": dict, "env": dict, "random": dict}


def _is_int(value: Any, low: int = 0) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _check_payload(path: Path, payload: dict[str, Any], kind: str) -> None:
    """Every part present and of its type, every number finite, the normaliser's statistics possible."""
    _need(path, payload, _PARTS[kind], "")
    _check_finite(payload, "", _failing(path))
    if any(not isinstance(v, torch.Tensor) for v in payload["policy"].values()):
        raise CheckpointError(f"{path}: policy holds something other than tensors")
    _check_normalisers(payload["policy"], _failing(path))
    if kind == CHECKPOINT_FORMAT:
        _need(path, payload["run"], _RUN_PARTS, "run's ")
        for name in ("actor_optimizer", "critic_optimizer"):
            _need(path, payload[name], {"state": dict, "param_groups": list}, f"{name}'s ")


def _failing(path: Path) -> Callable[[str], CheckpointError]:
    return lambda reason: CheckpointError(f"{path}: {reason}")


def _need(path: Path, tree: dict[str, Any], parts: dict[str, type], where: str) -> None:
    for key, kind in parts.items():
        if not isinstance(tree.get(key), kind):
            raise CheckpointError(f"{path}: {where}{key} is missing or not a {kind.__name__}")


def check_meta(path: str | os.PathLike, payload: dict[str, Any]) -> dict[str, Any]:
    """The run's metadata of a file :func:`read_file` gave, checked to be usable; returns it.

    Every reader that goes on to use the metadata (resuming, rolling out) calls this; a
    :class:`CheckpointError` names the file and the field.
    """
    fail = _failing(Path(path))
    meta = payload["meta"]
    if not isinstance(meta.get("env_id"), str) or not _is_int(meta.get("seed"), -(2**63)):
        raise fail("meta must hold the run's env_id (a string) and seed (an integer)")
    if not _is_int(meta.get("step")):
        raise fail(f"meta's step must be a whole number >= 0, not {meta.get('step')!r}")
    try:
        TD3DemoConfig.from_dict(meta["config"])
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise fail(f"meta's config is not a TD3 configuration: {error}") from None
    if payload["format"] == CHECKPOINT_FORMAT:
        _check_run_meta(meta, fail)
        if payload["run"]["algorithm"].get("num_timesteps") != meta["step"]:
            raise fail(f"run's step {payload['run']['algorithm'].get('num_timesteps')!r} is not meta's {meta['step']}")
    return meta


def _check_run_meta(meta: dict[str, Any], fail: Callable[[str], CheckpointError]) -> None:
    points = meta.get("restart_points")
    if not _is_int(meta.get("total_steps"), 1):
        raise fail(f"meta's total_steps must be a whole number >= 1, not {meta.get('total_steps')!r}")
    if not isinstance(points, dict) or not _is_int(points.get("count")) or not isinstance(points.get("digest"), str):
        raise fail("meta's restart_points must hold a count and a digest")
    names = {f.name: f.type for f in fields(EvalRecord)}
    curve = meta.get("curve")
    if not isinstance(curve, list) or not all(isinstance(row, dict) and set(row) == set(names) for row in curve):
        raise fail(f"meta's curve must be a list of rows of {', '.join(names)}")
    for row in curve:
        for name, value in row.items():
            if not isinstance(value, int | float) or isinstance(value, bool) or (names[name] == "int" and value % 1):
                raise fail(
                    f"meta's curve holds {name} {value!r}, not a{'n integer' if names[name] == 'int' else ' number'}"
                )
    try:
        Throughput.from_dict(meta["throughput"])
    except (KeyError, TypeError, ValueError) as error:
        raise fail(f"meta's throughput is damaged: {error}") from None


def _check_finite(tree: Any, where: str, fail: Callable[[str], CheckpointError]) -> None:
    """No NaN or inf, and no complex number, anywhere: in a tensor or a Python number, at any depth."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            _check_finite(value, f"{where}{'/' if where else ''}{key}", fail)
    elif isinstance(tree, list | tuple):
        for index, value in enumerate(tree):
            _check_finite(value, f"{where}[{index}]", fail)
    elif isinstance(tree, torch.Tensor):
        if tree.is_complex():
            raise fail(f"{where} holds complex numbers")
        if tree.is_floating_point() and not bool(torch.isfinite(tree).all()):
            raise fail(f"{where} holds NaN or inf")
    elif isinstance(tree, complex) or (isinstance(tree, float) and not math.isfinite(tree)):
        raise fail(f"{where} is {tree}")


def _check_normalisers(policy: dict[str, torch.Tensor], fail: Callable[[str], CheckpointError]) -> None:
    """Each observation normaliser's statistics could have come from observations: count >= 0, m2 >= 0."""
    for key in [k for k in policy if k.endswith("normaliser.count")]:
        prefix = key[: -len("count")]
        count, mean, m2 = (policy.get(prefix + name) for name in ("count", "mean", "m2"))
        if mean is None or m2 is None or count.shape != () or mean.ndim != 1 or m2.shape != mean.shape:
            raise fail(f"policy's {prefix[:-1]} lacks its statistics or has them of mismatched shapes")
        if float(count) < 0 or bool((m2 < 0).any()):
            raise fail(f"policy's {prefix[:-1]} holds a negative count or sum of squares")


def _check_optimizer(optimizer: torch.optim.Optimizer, state: dict[str, Any], name: str) -> None:
    """torch checks a loaded optimizer's groups, not its moments: each must have its parameter's shape."""
    params = [p for group in optimizer.param_groups for p in group["params"]]
    ids = [i for group in state["param_groups"] for i in group["params"]]
    if len(ids) != len(params):
        raise ValueError(f"{name} optimises {len(ids)} tensors, this model's {len(params)}")
    for index, param in zip(ids, params):
        for slot, value in state["state"].get(index, {}).items():
            if slot != "step" and isinstance(value, torch.Tensor) and value.shape != param.shape:
                raise ValueError(f"{name}'s {slot} of parameter {index} has shape {tuple(value.shape)}")


def _check_policy(policy: torch.nn.Module, state: dict[str, torch.Tensor]) -> None:
    """The names and shapes of the model's own state dict (torch's message for a mismatch runs over many lines)."""
    mine = policy.state_dict()
    if set(state) != set(mine):
        odd = sorted(set(state) ^ set(mine))
        raise ValueError(
            f"policy holds other tensors than this model's ({', '.join(odd[:3])}{', ...' if len(odd) > 3 else ''})"
        )
    for key, value in mine.items():
        if state[key].shape != value.shape:
            raise ValueError(f"policy's {key} has shape {tuple(state[key].shape)}, this model's {tuple(value.shape)}")


def load_policy_state(policy: torch.nn.Module, state: dict[str, torch.Tensor], path: str | os.PathLike) -> None:
    """A file's policy tensors into ``policy``; tensors of other names or shapes raise :class:`CheckpointError`."""
    try:
        _check_policy(policy, state)
        policy.load_state_dict(state)
    except (TypeError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{path}: does not fit this run's model: {_first_line(error)}") from None


def restore_checkpoint(model: TD3, payload: dict[str, Any], path: str | os.PathLike = "checkpoint") -> None:
    """Load a checkpoint into a model built by :func:`dexterity.rl.agent.make_agent` with the same config.

    A checkpoint that does not fit the model (a part missing, an array of another shape) raises
    :class:`CheckpointError` naming ``path``; the model is then left partly restored, to be thrown away.
    """
    try:
        _check_policy(model.policy, payload["policy"])
        _check_optimizer(model.actor.optimizer, payload["actor_optimizer"], "actor_optimizer")
        _check_optimizer(model.critic.optimizer, payload["critic_optimizer"], "critic_optimizer")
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
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError, OverflowError) as error:
        raise CheckpointError(f"{path}: does not fit this run's model: {_first_line(error)}") from None
