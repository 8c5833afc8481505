"""TD3 with action coupling and demonstration restarts (Charlesworth & Montana 2021, section 4).

Built on Stable-Baselines3's TD3, unchanged: the method lives in Gymnasium wrappers
(:mod:`~dexterity.rl.coupling`, :mod:`~dexterity.rl.restart_segments`) and in a critic that couples the
actions it is given (:mod:`~dexterity.rl.agent`). Entry points: :func:`train` and
:func:`rollout_policy`; configurations: :func:`td3_preset` and :class:`TD3DemoConfig`.

Needs the ``rl`` extra (torch, stable-baselines3).
"""

try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(
        "dexterity.rl needs torch and stable-baselines3: pip install torch==2.13.0 'stable-baselines3>=2.9,<2.10'"
        " (the pinned torch is the CPU build this project is tested with; an unpinned one pulls CUDA)"
    ) from error

from dexterity.rl.config import PRESETS, TD3DemoConfig, td3_preset
from dexterity.rl.curves import EvalRecord, plot_curves, read_curves, write_curves
from dexterity.rl.policy_rollout import load_policy, rollout_policy
from dexterity.rl.restart_points import RestartPoint, load_restart_points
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
    "read_curves",
    "rollout_policy",
    "spin_steps",
    "td3_preset",
    "train",
    "write_curves",
]


def __getattr__(name: str):
    """``dexterity.rl.preset``, the old name of :func:`td3_preset`, still works (with a warning)."""
    if name == "preset":
        import warnings

        warnings.warn("dexterity.rl.preset is now dexterity.rl.td3_preset", DeprecationWarning, stacklevel=2)
        return td3_preset
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
