"""Run a trained policy for any number of steps, past the 250-step training episodes if asked.

The paper's claim to check: the learned policy keeps spinning the pen beyond the episode length
it was trained on. The environment's time limit is replaced by ``steps``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym

from dexterity.rl.agent import CoupledTD3Policy, make_policy
from dexterity.rl.checkpoint import CheckpointError, check_meta, load_policy_state, read_file
from dexterity.rl.config import TD3DemoConfig
from dexterity.rl.coupling import ActionCoupling
from dexterity.rl.policy_evaluation import Episode, run_episode

POLICY_FILE = "policy.pt"
CHECKPOINT_FILE = "checkpoint.pt"


def load_policy(path: str | os.PathLike) -> tuple[CoupledTD3Policy, dict[str, Any]]:
    """The policy of a run folder, a ``policy.pt`` or a ``checkpoint.pt``, and the run's metadata.

    A damaged ``policy.pt`` raises :class:`CheckpointError`; its message points to the run's
    ``checkpoint.pt``, which holds the same policy, where there is one.
    """
    path = Path(path)
    file = path / POLICY_FILE if path.is_dir() else path
    try:
        payload = read_file(file)
        meta = check_meta(file, payload)
        config = TD3DemoConfig.from_dict(meta["config"])
        env = ActionCoupling(gym.make(meta["env_id"]), config.beta)
        policy = make_policy(env.observation_space, env.action_space, config)
        env.close()
        load_policy_state(policy, payload["policy"], file)
    except CheckpointError as error:
        spare = file.with_name(CHECKPOINT_FILE)
        if file.name == POLICY_FILE and spare.is_file():
            raise CheckpointError(f"{error}; the run's {spare} holds the same policy: roll that out instead") from None
        raise
    except gym.error.Error as error:  # an env_id gymnasium does not know
        raise CheckpointError(f"{file}: made for {meta['env_id']!r}, which cannot be made: {error}") from None
    policy.set_training_mode(False)
    return policy, meta


def rollout_policy(
    checkpoint: str | os.PathLike,
    steps: int = 1000,
    render_path: str | os.PathLike | None = None,
    *,
    frames: bool = False,
    seed: int = 0,
    width: int = 640,
    height: int = 480,
) -> Episode:
    """One deterministic episode of ``steps`` steps from a seeded reset.

    ``render_path`` (``.mp4`` or ``.gif``) writes a video of it; ``frames=True`` also returns the
    RGB frames (initial state, then one per step) in ``Episode.frames``. Rendering needs an
    offscreen OpenGL context (MUJOCO_GL=egl or osmesa).
    """
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    policy, meta = load_policy(checkpoint)
    render = frames or render_path is not None
    env = gym.make(
        meta["env_id"],
        max_episode_steps=steps,
        render_mode="rgb_array" if render else None,
        width=width,
        height=height,
    )
    coupled = ActionCoupling(env, policy.beta)
    try:
        episode = run_episode(policy, coupled, seed, render=render)
    finally:
        coupled.close()
    if render_path is not None:
        from dexterity.video import write_video

        write_video(episode.frames, render_path, fps=env.metadata.get("render_fps", 25))
    if not frames:
        episode.frames = []
    return episode
