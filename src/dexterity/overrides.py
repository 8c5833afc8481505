"""``KEY=VALUE`` settings from the command line, for any of the project's config dataclasses."""

from __future__ import annotations

import ast
from collections.abc import Sequence


def parse_overrides(pairs: Sequence[str]) -> dict[str, object]:
    """``["horizon=5", "schedule=constant"]`` -> ``{"horizon": 5, "schedule": "constant"}``.

    Values are Python literals where they parse as one, plain strings otherwise; ``-`` in a key
    reads as ``_`` (``carry-over=False``), so keys may be spelt as on the command line.
    """
    overrides: dict[str, object] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set takes KEY=VALUE, got {pair!r}")
        try:
            value = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            value = raw
        overrides[key.strip().replace("-", "_")] = value
    return overrides


def parse_preset_spec(spec: str) -> tuple[str, dict[str, object]]:
    """``"spline+patience=2+stop_when_held=True"`` -> ``("spline", {"patience": 2, "stop_when_held": True})``:
    a preset and its overrides in one word, as run names spell them."""
    name, *pairs = spec.split("+")
    return name, parse_overrides(pairs)
