"""dexterity: the dexterous-gym suite, TOPDM and TD3 from demonstrations on current MuJoCo.

Importing the package registers every environment id with Gymnasium.
"""

import os
import sys

# Offscreen rendering needs its GL backend chosen before mujoco is imported; EGL through Mesa
# works on machines with neither display nor GPU. An explicit MUJOCO_GL always wins.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from dexterity.envs.registry import register_all  # noqa: E402

__version__ = "0.1.0"

register_all()
