"""The task families of the suite as data: scene, goals, reward constants, reset rule.

Every registered id is generated from this table (see :mod:`dexterity.envs.registry`); a new
variant is a new row, not a new class or scene file.
"""

from __future__ import annotations

from dataclasses import dataclass

from dexterity.envs.goals import Box
from dexterity.envs.scenes import Camera, HandMount, SceneLayout, View

RESETS = ("settle", "overarm", "single_hand")

# mount orientations of the two facing hands (xyz euler, radians)
HAND_1_EULER = (1.5708, 0.0, 3.14159)
HAND_2_EULER = (1.5708, 3.14159, 3.14159)


@dataclass(frozen=True)
class Family:
    """One scene with its goal rule and reward constants.

    ``goal_boxes`` None means a single-hand goal (settled object plus offset); ``has_goal``
    False (PenSpin) means a flat observation and no goal at all.
    """

    name: str
    layout: SceneLayout
    reset: str
    max_episode_steps: int
    goal_boxes: tuple[Box, Box] | None = None
    pos_weight: float = 20.0
    reward_scale: float = 1.0
    has_goal: bool = True
    randomise_rotation: tuple[str, ...] = ("egg", "block")
    objects: tuple[str, ...] = ("egg", "block", "pen")
    floor_z_dropped: float | None = None

    def __post_init__(self) -> None:
        if self.reset not in RESETS:
            raise ValueError(f"unknown reset rule {self.reset!r}; known: {', '.join(RESETS)}")

    @property
    def camera(self) -> Camera:
        """The family's view: the scene's fixed camera ``view`` and the free camera's start."""
        return self.layout.view.camera

    @property
    def n_objects(self) -> int:
        return len(self.layout.object_starts)


# The views (tests/test_framing.py): each frames both hands, the objects and every goal the family
# can draw at every step of planned and rolled-out episodes, from a little above and to the side.
# Each lookat and distance is the nearest camera of this azimuth and elevation that shows all of
# those points with a 5 % margin at 4:3 (the test asks for 3 %).
# The floor is drawn where the physical one is, except in the catching scenes, whose floor lies 1 m
# down: theirs is drawn just below the hands, where the shadows fall.
VIEW_AZIMUTH, VIEW_ELEVATION = 20.0, -25.0


def _view(lookat: tuple[float, float, float], distance: float, floor_z: float | None = None) -> View:
    return View(Camera(lookat, distance, VIEW_AZIMUTH, VIEW_ELEVATION), floor_z)


_ONE_HAND_VIEW = _view((0.964, 0.942, 0.115), 0.5)
_UNDERARM_VIEW = _view((1.053, 0.607, 0.328), 1.354, floor_z=-0.05)
_UNDERARM = SceneLayout(
    hands=(HandMount((1.0, 1.35, 0.35), HAND_1_EULER), HandMount((1.0, 0.0, 0.35), HAND_2_EULER)),
    moving_bases=True,
    object_starts=((1.0, 0.35, 0.40),),
    floor_z=-1.0,
    view=_UNDERARM_VIEW,
)
_CATCH = {"pos_weight": 50.0, "reward_scale": 0.2}

FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family(
            "hand_over",
            SceneLayout(
                hands=(HandMount((1.0, 1.25, 0.15), HAND_1_EULER), HandMount((1.0, 0.25, 0.15), HAND_2_EULER)),
                object_starts=((1.0, 0.87, 0.20),),
                floor_z=0.0,
                view=_view((1.057, 0.701, 0.23), 0.963),
            ),
            reset="settle",
            max_episode_steps=75,
            goal_boxes=(
                Box(((0.96, 1.04), (0.81, 0.89), (0.20, 0.26))),
                Box(((0.96, 1.04), (0.60, 0.68), (0.20, 0.26))),
            ),
        ),
        Family(
            "catch_underarm",
            _UNDERARM,
            reset="settle",
            max_episode_steps=75,
            goal_boxes=(Box(((0.9, 1.1), (0.33, 0.50), (0.1, 0.4))), Box(((0.9, 1.1), (0.85, 1.02), (0.1, 0.4)))),
            **_CATCH,
        ),
        Family(
            "catch_underarm_hard",
            SceneLayout(
                hands=(HandMount((1.0, 1.65, 0.35), HAND_1_EULER), HandMount((1.0, -0.30, 0.35), HAND_2_EULER)),
                moving_bases=True,
                object_starts=((1.0, 0.05, 0.40),),
                floor_z=-1.0,
                view=_view((1.042, 0.564, 0.274), 1.922, floor_z=-0.05),
            ),
            reset="settle",
            max_episode_steps=75,
            goal_boxes=(
                Box(((0.97, 1.03), (0.08, 0.15), (0.15, 0.35))),
                Box(((0.97, 1.03), (1.20, 1.27), (0.15, 0.35))),
            ),
            **_CATCH,
        ),
        Family(
            "two_object_catch",
            SceneLayout(
                hands=_UNDERARM.hands,
                moving_bases=True,
                object_starts=((1.0, 0.35, 0.4), (1.0, 1.0, 0.4)),
                floor_z=-1.0,
                view=_UNDERARM_VIEW,
            ),
            reset="settle",
            max_episode_steps=75,
            goal_boxes=(
                Box(((0.97, 1.03), (0.38, 0.45), (0.15, 0.35))),
                Box(((0.97, 1.03), (0.90, 0.97), (0.15, 0.35))),
            ),
            **_CATCH,
        ),
        Family(
            "catch_overarm",
            SceneLayout(
                # hand 2's yaw is 3.14, not pi, in the original
                hands=(HandMount((1.0, 1.35, 0.15), (0.0, 0.0, 0.0)), HandMount((1.0, 0.0, 0.15), (0.0, 0.0, 3.14))),
                moving_bases=True,
                object_starts=((1.0, -0.2, 0.40267),),
                floor_z=-1.0,
                view=_view((1.004, 0.534, 0.323), 1.738, floor_z=-0.15),
            ),
            reset="overarm",
            max_episode_steps=75,
            goal_boxes=(Box(((0.9, 1.1), (-0.05, 0.05), (0.4, 0.5))), Box(((0.9, 1.1), (1.25, 1.35), (0.4, 0.5)))),
            **_CATCH,
        ),
        Family(
            "manipulate",
            SceneLayout(hands=(HandMount((1.0, 1.25, 0.15), HAND_1_EULER),), view=_ONE_HAND_VIEW),
            reset="single_hand",
            max_episode_steps=75,
            randomise_rotation=("block",),
            objects=("block", "pen"),
            floor_z_dropped=0.0,
        ),
        Family(
            "pen_spin",
            SceneLayout(hands=(HandMount((1.0, 1.25, 0.15), HAND_1_EULER),), view=_ONE_HAND_VIEW),
            reset="single_hand",
            max_episode_steps=250,
            has_goal=False,
            randomise_rotation=(),
            objects=("pen",),
        ),
    )
}

# the overarm throw starts from a fixed pose instead of settling (values of the original)
OVERARM_BASE_TZ = -0.0983158
OVERARM_HAND_2_RX = -0.438
