"""Each family's camera frames both hands, the objects and the goals at every step of an episode.

Tested by projection, not by eye: the world positions of the hands' bodies (forearm, palm,
fingertips) and the corners of their visual geoms' bounding boxes, of the objects and of the
goals are projected through the scene's camera ``view`` (its pose ``cam_xpos``/``cam_xmat`` and
``cam_fovy``, at the aspect of the render size) at every step of planned episodes (committed
under results/, and the authors' published ones where the shared data is present) and of rollouts
from reset, and must all land inside the picture with a margin. The projection itself is checked
against a rendered segmentation image, so that a wrong projection cannot pass the test.

Objects are seen while they are in the workspace around the hands: an object dropped onto or
through the drawn floor, or thrown past the catching hand, is out of the task and need not be.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import load_demonstration
from dexterity.envs.families import FAMILIES
from dexterity.envs.names import BACKDROP, VIEW_CAMERA
from dexterity.envs.registry import TASKS
from dexterity.sim.state import Snapshot

RESULTS = Path(__file__).resolve().parents[1] / "results"
WIDTH, HEIGHT = 640, 480  # the environments' default render size
MARGIN = 0.03  # of the picture's width and height, on every side
# The workspace: the box around both hands, WORKSPACE_PAD wider on every side and THROW_HEIGHT
# more above, down to DROPPED above the drawn floor. An object in it must be seen; one that has
# left it (dropped onto or through the floor, thrown past the catching hand) has failed the task.
WORKSPACE_PAD, THROW_HEIGHT, DROPPED = 0.15, 0.3, 0.05
RANDOM_ACTION = 0.3
HAND_BODIES = ("forearm", "palm", "ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
# planned episodes committed with the repository, by family
COMMITTED = {
    "hand_over": ["ablation-egg/*_seed0.npz", "topdm-quick-egg/*.npz"],
    "pen_spin": ["penspin-planner/*.npz"],
    **{
        family: [f"framing/{pattern}_*.npz"]
        for family, pattern in (
            ("catch_underarm", "EggCatchUnderarm-v0"),
            ("catch_underarm_hard", "EggCatchUnderarmHard-v0"),
            ("two_object_catch", "TwoEggCatchUnderArm-v0"),
            ("catch_overarm", "EggCatchOverarm-v0"),
            ("manipulate", "HandManipulateBlockFullPaper-v0"),
        )
    },
}
# the authors' published episodes (shared data), by family: folder and the id they run on
PUBLISHED = {
    "hand_over": ("EggHandOver-v0", "EggHandOver-v0"),
    "manipulate": ("HandManipulatePenFull-v0", "HandManipulatePenFullPaper-v0"),
}


def env_ids(family: str) -> list[str]:
    return [env_id for env_id, spec in TASKS.items() if spec.family == family and spec.reward_type == "dense"]


def project(model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixel coordinates (column, row) and depth of world points seen by the camera ``view``."""
    camera = model.camera(VIEW_CAMERA).id
    rotation = data.cam_xmat[camera].reshape(3, 3)  # columns: the camera's x (right), y (up), z (backwards)
    local = (points - data.cam_xpos[camera]) @ rotation
    depth = -local[:, 2]
    focal = 0.5 * height / np.tan(np.radians(model.cam_fovy[camera]) / 2)
    column = 0.5 * width + focal * local[:, 0] / depth
    row = 0.5 * height - focal * local[:, 1] / depth
    return np.stack([column, row, depth], axis=1)


class Tracked:
    """The points of a scene that the camera must show: hands, objects in play and goals."""

    def __init__(self, model: mujoco.MjModel, n_objects: int) -> None:
        self.model = model
        suffixes = ("", "_2") if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot0:palm_2") >= 0 else ("",)
        self.hand_bodies = [model.body(f"robot0:{b}{s}").id for s in suffixes for b in HAND_BODIES]
        self.hand_geoms = [
            g for g in range(model.ngeom) if model.geom(g).name.startswith("robot0:V_") and model.geom_group[g] == 1
        ]
        self.objects = [model.body(name).id for name in ("object", "object_2")[:n_objects]]
        self.floor_z = model.geom_pos[model.geom(BACKDROP).id][2]
        self.corners = np.array(list(itertools.product((-1, 1), repeat=3)), dtype=float)

    def points(self, data: mujoco.MjData, goal: np.ndarray) -> dict[str, np.ndarray]:
        boxes = []
        for g in self.hand_geoms:
            centre, half = self.model.geom_aabb[g][:3], self.model.geom_aabb[g][3:]
            boxes.append(data.geom_xpos[g] + (centre + self.corners * half) @ data.geom_xmat[g].reshape(3, 3).T)
        corners = np.concatenate(boxes)
        objects = data.xpos[self.objects]
        low, high = corners.min(axis=0) - WORKSPACE_PAD, corners.max(axis=0) + WORKSPACE_PAD
        high[2] += THROW_HEIGHT
        low[2] = max(low[2], self.floor_z + DROPPED)
        in_play = np.all((objects >= low) & (objects <= high), axis=1)
        return {
            "hand bodies": data.xpos[self.hand_bodies],
            "hand geom corners": corners,
            "objects": objects[in_play],
            "goals": goal.reshape(-1, 7)[:, :3] if goal.size else np.zeros((0, 3)),
        }


def unseen(model, data, what: str, points: np.ndarray) -> list[str]:
    """The points the camera does not show with the margin, as readable lines."""
    if not len(points):
        return []
    column, row, depth = project(model, data, points, WIDTH, HEIGHT).T
    inside = (
        (depth > 0)
        & (column >= MARGIN * WIDTH)
        & (column <= (1 - MARGIN) * WIDTH)
        & (row >= MARGIN * HEIGHT)
        & (row <= (1 - MARGIN) * HEIGHT)
    )
    return [
        f"{what} at {np.round(points[k], 3)} -> pixel ({column[k]:.0f}, {row[k]:.0f}) of {WIDTH} x {HEIGHT}"
        for k in np.flatnonzero(~inside)
    ]


def outside(model, data, tracked: Tracked, goal: np.ndarray) -> list[str]:
    """What the camera does not show of the hands, objects and goals; empty when all is seen."""
    return [line for what, points in tracked.points(data, goal).items() for line in unseen(model, data, what, points)]


def throw_arcs(family: str) -> np.ndarray:
    """Points of throws from every object start to every corner of every goal box: the straight
    line raised by a parabola, THROW_HEIGHT at its middle."""
    starts = np.array(FAMILIES[family].layout.object_starts)
    corners = np.concatenate([list(itertools.product(*box.ranges)) for box in FAMILIES[family].goal_boxes])
    s = np.linspace(0, 1, 11)[:, None]
    lift = np.array([0.0, 0.0, THROW_HEIGHT]) * 4 * s * (1 - s)
    return np.concatenate([a + s * (b - a) + lift for a in starts for b in corners])


def assert_seen(problems: list[str]) -> None:
    assert not problems, f"{len(problems)} points outside the picture, e.g.\n" + "\n".join(problems[:10])


def demonstration_episodes(family: str):
    """(name, env_id, states, goal) of the committed planned episodes of the family."""
    for pattern in COMMITTED.get(family, []):
        for path in sorted(RESULTS.glob(pattern)):
            demo = load_demonstration(path)
            yield path.name, demo.env_id, [demo.initial_state, *demo.states], demo.goal


def rollouts(env, seeds=(0, 1), steps=50):
    """States of episodes from reset: zero actions (every joint at the middle of its range), and
    random ones (uniform in [-0.3, 0.3], each held for 5 steps, as a planner's smooth plans are)."""
    for seed, kind in itertools.product(seeds, ("zero", "random")):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        states, action = [env.get_state().state], np.zeros(env.action_space.shape)
        for t in range(steps):
            if kind == "random" and t % 5 == 0:
                action = rng.uniform(-RANDOM_ACTION, RANDOM_ACTION, env.action_space.shape)
            env.step(action)
            states.append(env.get_state().state)
        yield f"{kind} actions from reset seed {seed}", states, env.goal


def check_states(env, name: str, states, goal: np.ndarray) -> list[str]:
    tracked = Tracked(env.model, env.family.n_objects)
    problems = []
    for t, state in enumerate(states):
        env.set_state(Snapshot(state, goal, t))
        mujoco.mj_forward(env.model, env.data)
        problems += [f"{name}, step {t}: {p}" for p in outside(env.model, env.data, tracked, goal)]
    return problems


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_the_view_frames_every_committed_planned_episode(family):
    problems, episodes = [], 0
    envs = {}
    for name, env_id, states, goal in demonstration_episodes(family):
        env = envs.setdefault(env_id, gym.make(env_id).unwrapped)
        problems += check_states(env, name, states, goal)
        episodes += 1
    if family in ("hand_over", "pen_spin"):
        assert episodes, f"no committed demonstration of {family} under {RESULTS}"
    if not episodes:
        pytest.skip(f"no planned episode of {family} is committed under {RESULTS}")
    assert_seen(problems)


@pytest.mark.parametrize("env_id", [i for f in sorted(FAMILIES) for i in env_ids(f)])
def test_the_view_frames_rollouts_from_reset(env_id):
    env = gym.make(env_id).unwrapped
    problems = []
    for name, states, goal in rollouts(env):
        problems += check_states(env, name, states, goal)
    assert_seen(problems)


@pytest.mark.parametrize("family", sorted(PUBLISHED))
def test_the_view_frames_the_authors_published_episodes(family, scdm_data):
    folder, env_id = PUBLISHED[family]
    env = gym.make(env_id).unwrapped
    tracked = Tracked(env.model, env.family.n_objects)
    files = sorted((scdm_data / "prerun" / folder).glob("*.npz"))
    assert files
    problems = []
    for path in files:
        record = np.load(path)
        goal = record["goal"]
        for t, qpos in enumerate(record["qpos"]):
            env.data.qpos[:] = qpos
            mujoco.mj_forward(env.model, env.data)
            problems += [f"{path.name}, step {t}: {p}" for p in outside(env.model, env.data, tracked, goal)]
    assert_seen(problems)


@pytest.mark.parametrize("family", sorted(f for f, d in FAMILIES.items() if d.goal_boxes is not None))
def test_the_view_frames_a_throw_from_every_start_to_every_goal(family):
    """A thrown object flies from its hand to its goal: along the line from every object start to
    every corner of every goal box, raised by an arc up to THROW_HEIGHT in the middle."""
    env = gym.make(env_ids(family)[0]).unwrapped
    env.reset(seed=0)
    mujoco.mj_forward(env.model, env.data)
    assert_seen(unseen(env.model, env.data, "thrown object", throw_arcs(family)))


@pytest.mark.parametrize("family", sorted(f for f in FAMILIES if FAMILIES[f].reset != "overarm"))
def test_objects_stay_in_play_in_the_rollouts(family):
    """The rule that lets an object out of the workspace go unseen must not excuse the rollouts'
    objects: where the reset leaves the object resting in a hand, it stays in play. (The overarm
    throw starts from a grip that zero actions let go of; its flight is checked by the arcs.)"""
    env = gym.make(env_ids(family)[0]).unwrapped
    tracked = Tracked(env.model, env.family.n_objects)
    in_play = total = 0
    for _, states, goal in rollouts(env):
        for t, state in enumerate(states):
            env.set_state(Snapshot(state, goal, t))
            mujoco.mj_forward(env.model, env.data)
            in_play += len(tracked.points(env.data, goal)["objects"])
            total += env.family.n_objects
    assert in_play >= 0.9 * total, f"{family}: objects in play at only {in_play} of {total} object-steps"


@pytest.mark.render
@pytest.mark.parametrize(
    "env_id, bodies",
    [
        ("EggHandOver-v0", ("object",)),
        ("TwoEggCatchUnderArm-v0", ("object", "object_2")),  # on the left and on the right
        ("EggCatchOverarm-v0", ("object",)),
    ],
)
def test_the_projection_agrees_with_the_rendered_picture(env_id, bodies):
    """Where the projection puts an object's centre, the rendered segmentation shows that object."""
    width, height = 160, 120
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    mujoco.mj_forward(env.model, env.data)
    hide_targets = mujoco.MjvOption()
    hide_targets.geomgroup[2] = 0  # the goal markers (group 2) would hide the objects they start on
    with mujoco.Renderer(env.model, height, width) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(env.data, VIEW_CAMERA, hide_targets)
        segmentation = renderer.render()
    for name in bodies:
        body = env.model.body(name).id
        column, row, _ = project(env.model, env.data, env.data.xpos[[body]], width, height)[0]
        r, c = int(round(row)), int(round(column))
        window = segmentation[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
        geoms = {int(g) for g, kind in window.reshape(-1, 2) if kind == mujoco.mjtObj.mjOBJ_GEOM}
        bodies = {int(env.model.geom_bodyid[g]) for g in geoms}
        assert body in bodies, f"{name}: the projection gives pixel ({c}, {r}), where the picture shows {bodies}"
