"""The observation, goal and action layout of every task family, index by index, as data.

Made from the same objects the environments are made from: the family table
(:data:`dexterity.envs.families.FAMILIES`) gives the scene, the scene gives the compiled model,
and :meth:`dexterity.envs.task.Task.observation_parts` gives the order in which the
environment's observation index is concatenated. So the layout cannot say one thing while
``env.step`` does another; ``tests/test_layout.py`` checks it against the environments anyway,
by writing known joint values and reading the observation back.

The layout is the same for every object of a family (egg, block and pen are all one free
joint). ``docs/observations.md`` is :func:`layout_markdown` (``dexterity datasets layout
--markdown``), and every Minari dataset that ``dexterity datasets build`` writes holds its
family's :meth:`Layout.as_dict` in its metadata.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco

from dexterity.envs.families import FAMILIES
from dexterity.envs.names import ACTUATOR_PREFIX, HAND_PREFIX, SECOND_HAND_SUFFIX
from dexterity.envs.rewards import POSE_SIZE
from dexterity.envs.task import Task, TaskSpec

__all__ = ["Layout", "Segment", "family_of", "format_layout", "layout_markdown", "observation_layout"]

# what each number of a free joint is (qpos: position, quaternion w x y z; qvel: linear, angular)
_FREE_QPOS = ("x", "y", "z", "qw", "qx", "qy", "qz")
_FREE_QVEL = ("vx", "vy", "vz", "wx", "wy", "wz")
_GOAL_PARTS = (("position", slice(0, 3)), ("orientation (quaternion w x y z)", slice(3, POSE_SIZE)))


@dataclass(frozen=True)
class Segment:
    """Entries ``start:stop`` of a vector: what they are and where each comes from.

    ``source`` is ``"qpos"`` or ``"qvel"`` (MuJoCo's arrays, ``addresses`` index them),
    ``"goal"`` (the desired goal, sampled at reset; ``addresses`` are the object's qpos entries
    that the achieved goal copies) or ``"ctrl"`` (an actuator per action, ``addresses`` are the
    actuator ids). ``names`` names every entry: a joint, a free joint's component
    (``object:joint qw``) or an actuator.
    """

    what: str
    start: int
    stop: int
    source: str
    addresses: tuple[int, ...]
    names: tuple[str, ...]

    @property
    def size(self) -> int:
        return self.stop - self.start

    def source_text(self) -> str:
        """``qpos[24:48]`` for a contiguous run of addresses, else the list."""
        array = _array(self)
        first, last = self.addresses[0], self.addresses[-1]
        if list(self.addresses) == list(range(first, last + 1)):
            return f"{array}[{first}:{last + 1}]"
        return f"{array}[{list(self.addresses)}]"

    def as_dict(self) -> dict:
        return {
            "what": self.what,
            "start": self.start,
            "stop": self.stop,
            "source": self.source,
            "addresses": list(self.addresses),
            "names": list(self.names),
        }


@dataclass(frozen=True)
class Layout:
    """One family's vectors: ``observation`` (the flat observation, the Dict's ``"observation"``
    for goal tasks), ``goal`` (``achieved_goal`` and ``desired_goal``; empty for PenSpin) and
    ``action``."""

    family: str
    env_ids: tuple[str, ...]
    nq: int
    nv: int
    nu: int
    observation: tuple[Segment, ...]
    goal: tuple[Segment, ...]
    action: tuple[Segment, ...]

    @property
    def observation_size(self) -> int:
        return self.observation[-1].stop

    @property
    def goal_size(self) -> int:
        return self.goal[-1].stop if self.goal else 0

    def as_dict(self) -> dict:
        return {
            "family": self.family,
            "env_ids": list(self.env_ids),
            "nq": self.nq,
            "nv": self.nv,
            "nu": self.nu,
            **{part: [s.as_dict() for s in getattr(self, part)] for part in ("observation", "goal", "action")},
        }


def _component_names(model: mujoco.MjModel) -> tuple[list[str], list[str]]:
    """The name of every qpos and every qvel entry: the joint's, with the component for free joints."""
    qpos, qvel = [""] * model.nq, [""] * model.nv
    for j in range(model.njnt):
        name, kind = model.joint(j).name, int(model.jnt_type[j])
        q, v = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        if kind == int(mujoco.mjtJoint.mjJNT_FREE):
            qpos[q : q + 7] = [f"{name} {c}" for c in _FREE_QPOS]
            qvel[v : v + 6] = [f"{name} {c}" for c in _FREE_QVEL]
        elif kind == int(mujoco.mjtJoint.mjJNT_BALL):
            qpos[q : q + 4] = [f"{name} {c}" for c in _FREE_QPOS[3:]]
            qvel[v : v + 3] = [f"{name} {c}" for c in _FREE_QVEL[3:]]
        else:
            qpos[q], qvel[v] = name, name
    return qpos, qvel


def _actuator_group(name: str, n_hands: int) -> str:
    hand = 2 if name.endswith(SECOND_HAND_SUFFIX) else 1
    base = name.startswith(f"{HAND_PREFIX}{ACTUATOR_PREFIX}base_")
    owner = f"hand {hand}" if n_hands > 1 else "hand"
    return f"{owner} {'base' if base else 'joint'} targets"


def _segments(parts: list[tuple[str, str, list[int], list[str]]]) -> tuple[Segment, ...]:
    out, start = [], 0
    for what, source, addresses, labels in parts:
        out.append(Segment(what, start, start + len(addresses), source, tuple(addresses), tuple(labels)))
        start += len(addresses)
    return tuple(out)


def family_of(name: str) -> str:
    """A family name as given, or the family of a registered environment id."""
    from dexterity.envs.registry import TASKS

    if name in FAMILIES:
        return name
    if name in TASKS:
        return TASKS[name].family
    raise ValueError(f"unknown family or environment id {name!r}; families: {', '.join(FAMILIES)}")


@functools.cache
def observation_layout(family: str) -> Layout:
    """The layout of ``family`` (a family name or any of its environment ids)."""
    from dexterity.envs.registry import TASKS

    family = family_of(family)
    definition = FAMILIES[family]
    task = Task.from_spec(TaskSpec(family, definition.objects[0]))
    model = task.model
    qpos_names, qvel_names = _component_names(model)
    names = {"qpos": qpos_names, "qvel": qvel_names}
    observation = _segments(
        [
            (what, source, [int(i) for i in index], [names[source][i] for i in index])
            for what, source, index in task.observation_parts()
        ]
    )
    goal_parts = []
    if definition.has_goal:
        for k, qpos in enumerate(task.object_qpos):
            name = f"object {k + 1}" if task.n_objects > 1 else "object"
            for part, where in _GOAL_PARTS:
                index = [int(i) for i in qpos[where]]
                goal_parts.append((f"{name} goal {part}", "goal", index, [qpos_names[i] for i in index]))
    actuators = [model.actuator(i).name for i in range(model.nu)]
    groups = [_actuator_group(name, task.n_hands) for name in actuators]
    action_parts: list[tuple[str, str, list[int], list[str]]] = []
    for i, (name, group) in enumerate(zip(actuators, groups)):
        if action_parts and action_parts[-1][0] == group:
            action_parts[-1][2].append(i)
            action_parts[-1][3].append(name)
        else:
            action_parts.append((group, "ctrl", [i], [name]))
    return Layout(
        family=family,
        env_ids=tuple(env_id for env_id, spec in TASKS.items() if spec.family == family),
        nq=model.nq,
        nv=model.nv,
        nu=model.nu,
        observation=observation,
        goal=_segments(goal_parts),
        action=_segments(action_parts),
    )


# ---------------------------------------------------------------------------------- text


def _span(names: tuple[str, ...]) -> str:
    return names[0] if len(names) == 1 else f"{names[0]} ... {names[-1]}"


def _vectors(layout: Layout) -> list[tuple[str, str, tuple[Segment, ...]]]:
    """``(short name, title, segments)`` of each vector of the family."""
    vectors = [("observation", "observation" if layout.goal else "observation (flat)", layout.observation)]
    if layout.goal:
        vectors.append(("goal", "achieved_goal / desired_goal", layout.goal))
    return [*vectors, ("action", "action", layout.action)]


def _array(segment: Segment) -> str:
    return "qpos" if segment.source == "goal" else segment.source


def format_layout(layout: Layout, indices: bool = False) -> str:
    """Plain text for the terminal: one line per segment, or per entry with ``indices``."""
    lines = [
        f"{layout.family}: {', '.join(layout.env_ids)}",
        f"  nq {layout.nq}, nv {layout.nv}, nu {layout.nu}; observation {layout.observation_size}, "
        f"goal {layout.goal_size}, action {layout.nu}",
    ]
    for _, title, segments in _vectors(layout):
        lines.append(f"  {title}:")
        for s in segments:
            if indices:
                for k, name in enumerate(s.names):
                    lines.append(f"    [{s.start + k:3d}] {s.what:46s} {_array(s)}[{s.addresses[k]}] {name}")
            else:
                lines.append(f"    [{s.start:3d}:{s.stop:3d}] {s.what:46s} {s.source_text():12s} {_span(s.names)}")
    return "\n".join(lines)


def _markdown_family(layout: Layout) -> list[str]:
    ids = ", ".join(f"`{env_id}`" for env_id in layout.env_ids)
    lines = [
        f"## `{layout.family}`",
        "",
        f"Environments: {ids}. Model: nq {layout.nq}, nv {layout.nv}, nu {layout.nu}.",
        "",
    ]
    for _, title, segments in _vectors(layout):
        lines += [
            f"**{title}** ({segments[-1].stop} numbers)",
            "",
            "| index | what | from | entries |",
            "|---|---|---|---|",
        ]
        for s in segments:
            lines.append(f"| {s.start}:{s.stop} | {s.what} | `{s.source_text()}` | `{_span(s.names)}` |")
        lines.append("")
    lines += ["<details><summary>every index</summary>", "", "| vector | index | what | from | entry |"]
    lines.append("|---|---|---|---|---|")
    for vector, _, segments in _vectors(layout):
        for s in segments:
            for k, name in enumerate(s.names):
                lines.append(f"| {vector} | {s.start + k} | {s.what} | `{_array(s)}[{s.addresses[k]}]` | `{name}` |")
    lines += ["", "</details>", ""]
    return lines


def layout_markdown(families: list[str] | None = None) -> str:
    """``docs/observations.md``: every family's layout, generated (``dexterity datasets layout --markdown``)."""
    families = list(FAMILIES) if families is None else [family_of(f) for f in families]
    lines = [
        "# Observation, goal and action layout",
        "",
        "Generated by `dexterity datasets layout --markdown` from the family table the environments are",
        "built from (`dexterity.envs.layout`); `tests/test_layout.py` checks it against the environments",
        "and that this file is up to date. Do not edit by hand.",
        "",
        "- Goal tasks return a Dict: `observation` (below), `achieved_goal` (the objects' poses, copied",
        "  from `qpos` as listed) and `desired_goal` (the same layout, sampled at reset). PenSpin returns",
        "  the flat observation and has no goal.",
        "- A free joint's `qpos` is position `x y z` then quaternion `qw qx qy qz`; its `qvel` is linear",
        "  velocity `vx vy vz` (world frame) then angular velocity `wx wy wz` (body frame).",
        "- The goal markers' free joints (`target:joint...`) are in `qpos`/`qvel` but not in any",
        "  observation: they are moved to the goal only for rendering.",
        "- The layout is the same for every object of a family (egg, block, pen: one free joint each).",
        "- `from` gives the entries of MuJoCo's `data.qpos`, `data.qvel` or `data.ctrl` (actuator ids).",
        "- Actions are absolute targets in [-1, 1]: `ctrl = clip(c + a * h, lo, hi)`, with `c` and `h` the",
        "  centre and half-width of the actuator's `ctrlrange`.",
        "",
    ]
    for family in families:
        lines += _markdown_family(observation_layout(family))
    return "\n".join(lines).rstrip() + "\n"
