"""Where the Shadow hand model lives on disk.

The hand model, meshes and textures come from the installed ``gymnasium-robotics`` wheel. Its
environment modules crash on current MuJoCo, so the package is located with ``importlib`` and
never imported.
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

_PACKAGE = "gymnasium_robotics"
_HAND_SUBDIR = ("envs", "assets", "hand")


@functools.cache
def hand_asset_dir() -> Path:
    """The folder holding ``manipulate_*.xml``, ``robot.xml`` and ``shared.xml``."""
    spec = importlib.util.find_spec(_PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(
            f"the Shadow hand assets come from the '{_PACKAGE.replace('_', '-')}' package, which is"
            " not installed; run `pip install gymnasium-robotics`"
        )
    folder = Path(next(iter(spec.submodule_search_locations))).joinpath(*_HAND_SUBDIR)
    if not (folder / "robot.xml").is_file():
        raise FileNotFoundError(f"no Shadow hand model (robot.xml) in {folder}")
    return folder


def hand_scene_file(object_name: str) -> Path:
    """The single-hand scene file for an object, the base of every composed scene."""
    path = hand_asset_dir() / f"manipulate_{object_name}.xml"
    if not path.is_file():
        raise FileNotFoundError(f"no single-hand scene for object {object_name!r} at {path}")
    return path
