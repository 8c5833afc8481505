"""dexterity: the dexterous-gym suite, TOPDM and TD3 from demonstrations on current MuJoCo.

Importing the package registers every environment id with Gymnasium.
"""

import os
import sys

# Offscreen rendering needs its GL backend chosen before mujoco is imported; EGL through Mesa
# works on machines with neither display nor GPU. An explicit MUJOCO_GL always wins.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

# mujoco refuses an unknown backend deep inside its own import; say which values work instead
_GL_BACKENDS = {"linux": ("egl", "osmesa", "glx", "glfw"), "darwin": ("cgl", "glfw"), "win32": ("wgl", "glfw")}
_GL_SWITCHES = ("", "enable", "enabled", "on", "true", "1", "disable", "disabled", "off", "false", "0")
_gl = os.environ.get("MUJOCO_GL", "").lower().strip()
_backends = next((b for prefix, b in _GL_BACKENDS.items() if sys.platform.startswith(prefix)), ("glfw",))
if _gl not in _GL_SWITCHES + _backends:
    raise ImportError(
        f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not an OpenGL backend MuJoCo knows on {sys.platform}: "
        f"set it to one of {', '.join(_backends)} (or 'disable'), or unset it"
    )

from dexterity.envs.registry import register_all  # noqa: E402

__version__ = "0.1.0"

register_all()
