"""Every name the composed scenes use for their joints, actuators, bodies, geoms and sites.

The names are the original models' (the published trajectories and stored states are indexed
through them): the Shadow hand's elements are prefixed ``robot0:``; a second hand is the same
hand attached with the suffix ``_2``; an object and its goal marker are the free bodies
``object`` and ``target``, a second pair ``object_2`` and ``target_2``. Build names here, with the
helpers below, rather than spelling them where they are used.
"""

from __future__ import annotations

HAND_PREFIX = "robot0:"
"""Prefix of every element of a Shadow hand (both hands: the second one keeps it)."""
SECOND_HAND_SUFFIX = "_2"
"""Suffix of every element of the second hand."""
ACTUATOR_PREFIX = "A_"
"""An actuator is named after its joint: ``robot0:A_<joint>``."""
HAND_MOUNT = f"{HAND_PREFIX}hand mount"
"""The body a hand hangs from; a moving hand's base joints are added to it."""

OBJECT = "object"
TARGET = "target"
"""The goal marker: a copy of the object without contacts, moved to the goal only for rendering."""
ROLES = (OBJECT, TARGET)
HIDDEN = "hidden"
"""The object's massless inner geom (``object_hidden``) and its material (``material:hidden``)."""
FLOOR_GEOM = "floor0"
"""The floor geom of the single-hand scene files."""

VIEW_CAMERA = "view"
"""The camera every composed scene has: the family's view of both hands, objects and goals."""
BACKDROP = "backdrop"
"""The drawn floor, a plane geom of the world body without contacts: for depth only, no physics."""
BACKDROP_MATERIAL = "material:backdrop"
BACKDROP_TEXTURE = "texture:backdrop"
KEY_LIGHT = "light0"
"""The scene files' directional light; composed scenes let it cast shadows."""


def hand_suffix(hand: int) -> str:
    """Name suffix of the ``hand``-th hand (0: none, 1: ``_2``)."""
    return "" if hand == 0 else SECOND_HAND_SUFFIX


def object_suffix(index: int) -> str:
    """Name suffix of the ``index``-th object and its target (``object``, ``object_2``)."""
    return "" if index == 0 else f"_{index + 1}"


def hand_joint(joint: str, hand: int = 0) -> str:
    """``robot0:<joint>`` of the first hand, ``robot0:<joint>_2`` of the second."""
    return f"{HAND_PREFIX}{joint}{hand_suffix(hand)}"


def hand_body(name: str, hand: int = 0) -> str:
    """A body of a hand: ``robot0:palm`` of the first hand, ``robot0:palm_2`` of the second."""
    return f"{HAND_PREFIX}{name}{hand_suffix(hand)}"


def hand_actuator(joint: str, hand: int = 0) -> str:
    """The actuator of a hand joint: ``robot0:A_<joint>`` (``_2`` for the second hand)."""
    return hand_joint(f"{ACTUATOR_PREFIX}{joint}", hand)


def body(role: str, index: int = 0) -> str:
    """The free body (and main geom) of the ``index``-th object or target: ``object``, ``target_2``."""
    return f"{role}{object_suffix(index)}"


def hidden_geom(role: str, index: int = 0) -> str:
    return f"{role}_{HIDDEN}{object_suffix(index)}"


def free_joint(role: str, index: int = 0) -> str:
    """``object:joint``, ``target:joint_2``, ..."""
    return _scoped(role, "joint", index)


def site(role: str, name: str, index: int = 0) -> str:
    """``object:center``, ``object:top``, ``target:center_2``, ..."""
    return _scoped(role, name, index)


def _scoped(role: str, name: str, index: int) -> str:
    return f"{role}:{name}{object_suffix(index)}"


def material(name: str) -> str:
    """A material of the scene files: ``material:object``, ``material:target``, ``material:hidden``."""
    return f"material:{name}"
