"""The README's pictures: each family's view at steps 0, 10, 25 and 50 of a planned episode.

For every family, the planned episode is the first of the given demonstrations (files or folders,
default ``results/``) whose task belongs to the family and that lasts at least 50 steps,
preferring solved episodes, then higher returns. The authors' published ``.npz`` files (the
``prerun`` folders of the shared data) may be given too; they are converted on the fly.

    .venv/bin/python scripts/framing_strips.py                       # docs/framing-<family>.png
    .venv/bin/python scripts/framing_strips.py results ../shared/data/scdm/prerun/HandManipulatePenFull-v0

Each picture is one strip of four stills, quantised to a 256-colour palette to stay small.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import dexterity  # noqa: F401
from dexterity.data.convert import read_any_demonstration
from dexterity.data.demonstration import Demonstration, DemonstrationError, expand_paths
from dexterity.envs.families import FAMILIES
from dexterity.envs.registry import TASKS
from dexterity.video import frame_strip

ROOT = Path(__file__).resolve().parents[1]
STEPS = (0, 10, 25, 50)


def read(path: Path) -> Demonstration | None:
    """A file that is no demonstration is passed over: the strips take whatever a folder holds."""
    try:
        return read_any_demonstration(path)
    except DemonstrationError:
        return None


def episodes_by_family(sources: list[str]) -> dict[str, Demonstration]:
    best: dict[str, tuple[tuple, Demonstration]] = {}
    for path in expand_paths(sources):
        demo = read(Path(path))
        if demo is None or demo.env_id not in TASKS or demo.steps < max(STEPS):
            continue
        family = TASKS[demo.env_id].family
        rank = (demo.solved, sum(demo.rewards))
        if family not in best or rank > best[family][0]:
            best[family] = (rank, demo)
    return {family: demo for family, (_, demo) in best.items()}


def write_png(image: np.ndarray, path: Path) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sources", nargs="*", default=[str(ROOT / "results")], help="demonstration files or folders")
    parser.add_argument("--out", default=str(ROOT / "docs"), help="folder of the pictures (default docs/)")
    parser.add_argument("--width", type=int, default=320, help="width of one still")
    parser.add_argument("--height", type=int, default=240)
    args = parser.parse_args(argv)

    found = episodes_by_family(args.sources)
    for family in FAMILIES:
        demo = found.get(family)
        if demo is None:
            print(f"{family}: no planned episode of {max(STEPS)} steps or more in {', '.join(args.sources)}")
            continue
        path = Path(args.out) / f"framing-{family}.png"
        write_png(frame_strip(demo, STEPS, args.width, args.height), path)
        source = demo.config.get("source_path") or demo.config.get("name")
        print(f"{family}: {demo.env_id} seed {demo.seed} ({source}), {path.stat().st_size // 1024} KB -> {path}")
    missing = set(FAMILIES) - set(found)
    if missing:
        sys.exit(f"no picture for {', '.join(sorted(missing))}")


if __name__ == "__main__":
    main()
