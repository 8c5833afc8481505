"""TD3 with action coupling and demonstration restarts (Charlesworth & Montana 2021, section 4).

Built on Stable-Baselines3's TD3, unchanged: the method lives in Gymnasium wrappers
(:mod:`~dexterity.rl.coupling`, :mod:`~dexterity.rl.segments`) and in a critic that couples the
actions it is given (:mod:`~dexterity.rl.agent`). Entry points: :func:`train` and
:func:`rollout_policy`; configurations: :func:`preset` and :class:`TD3DemoConfig`.

Needs the ``rl`` extra (torch, stable-baselines3).
"""

try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(
        "dexterity.rl needs torch and stable-baselines3: pip install torch==2.13.0 'stable-baselines3>=2.3,<3'"
        " (the pinned torch is the CPU build this project is tested with; an unpinned one pulls CUDA)"
    ) from error

from dexterity.rl.config import PRESETS, TD3DemoConfig, preset
from dexterity.rl.curves import EvalRecord, plot_curves, read_curves, write_curves
from dexterity.rl.restarts import RestartPoint, load_restart_points
from dexterity.rl.rollout import load_policy, rollout_policy
from dexterity.rl.spin import spin_steps
from dexterity.rl.trainer import TrainResult, train

__all__ = [
    "PRESETS",
    "EvalRecord",
    "RestartPoint",
    "TD3DemoConfig",
    "TrainResult",
    "load_policy",
    "load_restart_points",
    "plot_curves",
    "preset",
    "read_curves",
    "rollout_policy",
    "spin_steps",
    "train",
    "write_curves",
]
