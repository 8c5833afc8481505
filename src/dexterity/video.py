"""Videos of demonstrations: offscreen frames with the goal marker, written with imageio.

One demonstration films as a clip (:func:`demonstration_frames`); several as a grid of clips
(:func:`comparison_frames`), each tile labelled with its method and an overlay of the step, the
step's reward and success (:func:`annotate`, text drawn with Pillow, which imageio brings); a few
chosen steps as a strip of stills (:func:`frame_strip`, the README's pictures).
"""

from __future__ import annotations

import errno
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.sim.state import Snapshot

VIDEO_SUFFIXES = (".mp4", ".gif")


BACKGROUND = (24, 24, 28)  # the grid's empty tiles
SUCCESS_GREEN, TEXT_GREY = (120, 230, 120), (215, 215, 215)


def demonstration_frames(
    demo: Demonstration,
    width: int = 640,
    height: int = 480,
    camera: str | None = None,
    steps: Sequence[int] | None = None,
) -> list[np.ndarray]:
    """One frame of the initial state and one after every step (or after each of ``steps``).

    ``camera``: None the family's view; a camera name or ``"free"`` (see ``HandEnv``).
    """
    options = {} if camera is None else {"camera": camera}
    env = make_planning_env(demo.env_id, render_mode="rgb_array", width=width, height=height, **options)
    states = [demo.initial_state, *demo.states]
    try:
        frames = []
        for t in range(len(states)) if steps is None else steps:
            env.set_state(Snapshot(states[t], demo.goal, t))
            frames.append(env.render())
        return frames
    finally:
        env.close()


def method_label(demo: Demonstration) -> str:
    """The method a demonstration was planned with: its configuration's name (``quick+horizon=5``)."""
    return str(demo.config.get("name") or demo.config.get("method") or "unknown method")


def annotate(frames: Sequence[np.ndarray], demo: Demonstration, label: str | None = None) -> list[np.ndarray]:
    """Frames of ``demo`` (initial state first) with its label above and, below, the step, the
    reward of the step that led to the frame and whether it succeeded."""
    label = method_label(demo) if label is None else label
    subtitle = f"{demo.env_id}  seed {demo.seed}"
    annotated = []
    for t, frame in enumerate(frames):
        if t == 0:
            status, done = f"step 0/{demo.steps}   initial state", False
        else:
            k = min(t, demo.steps) - 1
            done = bool(demo.success[k])
            status = f"step {k + 1}/{demo.steps}   reward {demo.rewards[k]:.3f}   success {'yes' if done else 'no'}"
        annotated.append(_draw_text(frame, [(label, TEXT_GREY), (subtitle, TEXT_GREY)], (status, done)))
    return annotated


def grid(clips: Sequence[Sequence[np.ndarray]], columns: int | None = None) -> list[np.ndarray]:
    """Clips as tiles, ``columns`` to a row (None: all in one row); a shorter clip holds its last
    frame, tiles left over in the last row stay dark. The clips' frames must have one size."""
    columns = len(clips) if columns is None else columns
    if columns < 1:
        raise ValueError(f"a grid needs at least one column, got {columns}")
    shapes = {c[0].shape for c in clips}
    if len(shapes) != 1:
        raise ValueError(f"every clip of a grid needs frames of one size, got {sorted(shapes)}")
    (shape,) = shapes
    blank = np.empty(shape, dtype=np.uint8)
    blank[...] = BACKGROUND
    rows = math.ceil(len(clips) / columns)
    tiles = [*clips, *([[blank]] * (rows * columns - len(clips)))]
    length = max(len(c) for c in clips)
    frames = []
    for i in range(length):
        at_i = [c[min(i, len(c) - 1)] for c in tiles]
        rows_i = [np.concatenate(at_i[r * columns : (r + 1) * columns], axis=1) for r in range(rows)]
        frames.append(np.concatenate(rows_i))
    return frames


def side_by_side(clips: Sequence[list[np.ndarray]]) -> list[np.ndarray]:
    """Clips next to each other; a shorter clip holds its last frame."""
    return grid(clips)


def auto_columns(n: int) -> int:
    """One row for up to three clips, else the smallest square grid that holds them."""
    return n if n <= 3 else math.ceil(math.sqrt(n))


def comparison_frames(
    demos: Sequence[Demonstration],
    width: int = 320,
    height: int = 240,
    columns: int | None = None,
    labels: Sequence[str] | None = None,
    camera: str | None = None,
) -> list[np.ndarray]:
    """Several demonstrations (methods on one task and seed, say) as a grid of labelled clips.

    ``columns`` None lays them out by :func:`auto_columns`; ``labels`` default to each method.
    """
    if labels is not None and len(labels) != len(demos):
        raise ValueError(f"{len(labels)} labels for {len(demos)} demonstrations")
    clips = [
        annotate(demonstration_frames(demo, width, height, camera), demo, None if labels is None else labels[i])
        for i, demo in enumerate(demos)
    ]
    return grid(clips, auto_columns(len(demos)) if columns is None else columns)


def frame_strip(
    demo: Demonstration,
    steps: Sequence[int] = (0, 10, 25, 50),
    width: int = 320,
    height: int = 240,
    camera: str | None = None,
) -> np.ndarray:
    """Stills of ``demo`` after the given steps (0: the initial state), side by side, each marked
    with its step; steps past the end of the demonstration are refused."""
    late = [t for t in steps if not 0 <= t <= demo.steps]
    if late:
        raise ValueError(f"steps {late} are not in the demonstration of {demo.steps} steps")
    frames = demonstration_frames(demo, width, height, camera, steps)
    labelled = [_draw_text(f, [], (f"{demo.env_id}  step {t}", False)) for f, t in zip(frames, steps)]
    return np.concatenate(labelled, axis=1)


def _font(size: int):
    try:
        from PIL import ImageFont
    except ImportError as error:
        raise ImportError(
            "labelled frames need Pillow, which imageio brings: pip install 'dexterity[video]'"
        ) from error
    return ImageFont.load_default(size=size)


def _draw_text(frame: np.ndarray, header: Sequence[tuple[str, tuple]], footer: tuple[str, bool]) -> np.ndarray:
    """``frame`` with header lines on a dark band at the top and one status line at the bottom."""
    from PIL import Image, ImageDraw

    height, width = frame.shape[:2]
    size = max(9, height // 20)
    font, pad = _font(size), max(2, size // 4)
    image = Image.fromarray(frame).convert("RGBA")
    bands = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(bands)
    line = size + pad
    if header:
        draw.rectangle([0, 0, width, pad + line * len(header)], fill=(0, 0, 0, 150))
    draw.rectangle([0, height - line - pad, width, height], fill=(0, 0, 0, 150))
    image = Image.alpha_composite(image, bands)
    draw = ImageDraw.Draw(image)
    for i, (text, colour) in enumerate(header):
        draw.text((pad, pad + i * line), _fit(draw, text, font, width - 2 * pad), font=font, fill=colour)
    text, success = footer
    draw.text((pad, height - line), _fit(draw, text, font, width - 2 * pad), font=font,
              fill=SUCCESS_GREEN if success else TEXT_GREY)  # fmt: skip
    return np.asarray(image.convert("RGB"))


def _fit(draw, text: str, font, width: int) -> str:
    """``text``, cut short with an ellipsis where it is wider than ``width`` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "...", font=font) > width:
        text = text[:-1]
    return text + "..."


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
