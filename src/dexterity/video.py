"""Videos of demonstrations: offscreen frames with the goal marker, written with imageio."""

from __future__ import annotations

import errno
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.sim.state import Snapshot

VIDEO_SUFFIXES = (".mp4", ".gif")


def demonstration_frames(demo: Demonstration, width: int = 640, height: int = 480) -> list[np.ndarray]:
    """One frame of the initial state and one after every step, camera of the task's family."""
    env = make_planning_env(demo.env_id, render_mode="rgb_array", width=width, height=height)
    try:
        frames = []
        for t, state in enumerate([demo.initial_state, *demo.states]):
            env.set_state(Snapshot(state, demo.goal, t))
            frames.append(env.render())
        return frames
    finally:
        env.close()


def side_by_side(clips: Sequence[list[np.ndarray]]) -> list[np.ndarray]:
    """Clips next to each other; a shorter clip holds its last frame."""
    length = max(len(c) for c in clips)
    return [np.concatenate([c[min(i, len(c) - 1)] for c in clips], axis=1) for i in range(length)]


def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: int = 25) -> Path:
    """``.mp4`` (H.264 through imageio-ffmpeg) or ``.gif``, at the environment's frame rate."""
    path = Path(path)
    if path.suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video file must end in {' or '.join(VIDEO_SUFFIXES)}, got {path.name!r}")
    try:
        import imageio.v3 as iio
    except ImportError as error:
        raise ImportError("videos need imageio: pip install 'dexterity[video]'") from error
    _check_writable(path)
    if path.suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264", macro_block_size=8)
        if path.stat().st_size == 0:  # ffmpeg says why on its stderr but raises nothing
            raise OSError(errno.EIO, "ffmpeg wrote no video", str(path))
    return path


def _check_writable(path: Path) -> None:
    """Create the folder and the file, or raise the OSError that names the path and the reason.

    ffmpeg, given a path it cannot write, prints to its stderr and leaves no file, and imageio
    raises nothing; so the path is tried here first, before any frame is encoded.
    """
    for folder in (path.parent, *path.parent.parents):
        if folder.exists():
            if not folder.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, "cannot write the video, not a folder", str(folder))
            break
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.open("wb").close()
    except OSError as error:
        reason = f"cannot write the video, {(error.strerror or str(error)).lower()}"
        raise type(error)(error.errno, reason, error.filename or str(path)) from None
