"""The kind of every field of a config dataclass, checked before its ranges are.

``--set log_reward_weight=nan`` reaches a config as the string ``"nan"``, and a float NaN passes
every range test (``nan < 0`` is false), so without this a wrong kind surfaces as a ``TypeError``
deep in validation, or as a planner that silently scores every rollout NaN. Each field is
checked against its annotation: numpy's scalars count as the Python kind they stand for.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

_KINDS = {"bool": "True or False", "int": "a whole number", "float": "a finite number", "str": "a string"}


def is_kind(kind: str, value: object) -> bool:
    """Whether ``value`` is of ``kind``, one of ``bool``, ``int``, ``float`` (finite) or ``str``."""
    boolean = isinstance(value, bool | np.bool_)
    if kind == "bool":
        return boolean
    if kind == "int":
        return isinstance(value, numbers.Integral) and not boolean
    if kind == "float":
        return isinstance(value, numbers.Real) and not boolean and math.isfinite(value)
    return isinstance(value, str)


def kind_problems(config: object) -> list[str]:
    """One message per field of ``config`` whose value is not of its annotated kind (``bool``,
    ``int``, ``float``, ``str``; other annotations are left to the class's own checks)."""
    return [
        f"{field.name} must be {_KINDS[field.type]}, got {getattr(config, field.name)!r}"
        for field in dataclasses.fields(config)
        if field.type in _KINDS and not is_kind(field.type, getattr(config, field.name))
    ]
