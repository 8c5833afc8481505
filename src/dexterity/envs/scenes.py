"""Scenes composed at run time from the installed single-hand Shadow model.

Every scene starts from the ``manipulate_<object>.xml`` file that gymnasium-robotics installs
(its hand, options, defaults, materials and floor) and is changed with ``mujoco.MjSpec``: the
hand mount is moved, a second hand is attached with the name suffix ``_2``, base joints and
actuators are added for moving hands, and the object and its goal marker are re-attached after
the hands so that the joint order (hand 1, hand 2, object, target, object_2, target_2) matches
the original models, whose published trajectories and stored states depend on it.

A scene's :class:`View` is presentation only: a fixed camera, a drawn floor without contacts, a
neutral sky and a shadow-casting light. It adds no body, joint, actuator or colliding geom (so the
state vector keeps its size), and a scene composed without it steps to the same bits.
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from dexterity.envs import names
from dexterity.envs.assets import hand_scene_file
from dexterity.envs.names import HAND_MOUNT, OBJECT, ROLES, TARGET, hand_suffix

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class HandMount:
    """World pose of one hand's mount body (MJCF ``xyz`` euler angles, radians)."""

    pos: Vec3
    euler: Vec3


@dataclass(frozen=True)
class BaseAxis:
    """One degree of freedom of a moving hand base and its position actuator.

    The actuator force is ``gain * ctrl - stiffness * q``: a spring towards a set point, as the
    original's affine-bias general actuators.
    """

    name: str
    kind: str  # "slide" or "hinge"
    axis: Vec3
    damping: float
    gain: float
    stiffness: float


BASE_AXES: tuple[BaseAxis, ...] = (
    BaseAxis("base_tx", "slide", (1, 0, 0), 400.0, 100.0, 500.0),
    BaseAxis("base_ty", "slide", (0, 1, 0), 400.0, 100.0, 500.0),
    BaseAxis("base_tz", "slide", (0, 0, 1), 400.0, 40.0, 500.0),
    BaseAxis("base_rx", "hinge", (1, 0, 0), 100.0, 500.0, 700.0),
    BaseAxis("base_ry", "hinge", (0, 1, 0), 100.0, 200.0, 1000.0),
    BaseAxis("base_rz", "hinge", (0, 0, 1), 100.0, 200.0, 1000.0),
)


@dataclass(frozen=True)
class Camera:
    """A view as MuJoCo's free camera (``MjvCamera``) fields, degrees, and its vertical field of view.

    The scene's fixed camera is placed from it (:meth:`pose`), so the fixed camera and a free camera
    with these fields (``fovy`` being the model's default, 45) see the same picture.
    """

    lookat: Vec3
    distance: float
    azimuth: float
    elevation: float
    fovy: float = 45.0

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit vectors forward (the viewing direction), up and right, as ``mjv_updateCamera`` makes them."""
        az, el = np.radians(self.azimuth), np.radians(self.elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        up = np.array([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
        return forward, up, np.cross(forward, up)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and orientation (quaternion w x y z) of the fixed camera: it looks along its -z."""
        forward, up, right = self.axes()
        position = np.asarray(self.lookat, dtype=np.float64) - self.distance * forward
        quaternion = np.zeros(4)
        mujoco.mju_mat2Quat(quaternion, np.column_stack([right, up, -forward]).ravel())
        return position, quaternion

    def free_camera(self) -> mujoco.MjvCamera:
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:], camera.distance = self.lookat, self.distance
        camera.azimuth, camera.elevation = self.azimuth, self.elevation
        return camera


@dataclass(frozen=True)
class View:
    """What a scene looks like, no physics: its camera and the height of the drawn floor.

    ``floor_z`` None draws the floor where the physical one is; the catching scenes' physical floor
    lies 1 m down, out of reach, and theirs is drawn just below the hands, where the shadows fall.
    """

    camera: Camera
    floor_z: float | None = None
    floor_tile: float = 0.1  # edge of one checker square, metres


@dataclass(frozen=True)
class SceneLayout:
    """Everything that distinguishes one scene family from another."""

    hands: tuple[HandMount, ...]
    moving_bases: bool = False
    object_starts: tuple[Vec3, ...] = ((1.0, 0.87, 0.2),)
    floor_z: float | None = None  # None keeps the single-hand file's floor
    view: View | None = None  # None: the scene files' look, no camera of its own

    def __post_init__(self) -> None:
        if len(self.hands) not in (1, 2):
            raise ValueError(f"a scene has one or two hands, got {len(self.hands)}")
        if not 1 <= len(self.object_starts) <= 2:
            raise ValueError(f"a scene has one or two objects, got {len(self.object_starts)}")
        if len(self.hands) == 1 and (self.moving_bases or len(self.object_starts) != 1):
            raise ValueError("single-hand scenes have a fixed hand and one object")


@dataclass(frozen=True)
class ObjectShape:
    """The geometry of a manipulated object, as in the single-hand scene files.

    ``hidden_size`` is the slightly smaller massless inner geom that the files use to show the
    hidden faces' texture; ``end_sites`` marks the pen's tips (local z +- half-length).
    """

    geom_type: mujoco.mjtGeom
    size: Vec3
    density: float | None = None
    hidden_size: Vec3 | None = None
    end_sites: float | None = None
    start_euler: Vec3 = (0.0, 0.0, 0.0)


OBJECT_SHAPES: dict[str, ObjectShape] = {
    "egg": ObjectShape(mujoco.mjtGeom.mjGEOM_ELLIPSOID, (0.03, 0.03, 0.04), None, (0.029, 0.029, 0.03)),
    "block": ObjectShape(mujoco.mjtGeom.mjGEOM_BOX, (0.025, 0.025, 0.025), 567.0, (0.024, 0.024, 0.024)),
    "pen": ObjectShape(mujoco.mjtGeom.mjGEOM_CAPSULE, (0.008, 0.1, 0.0), end_sites=0.1, start_euler=(-1.0, 1.0, 0.0)),
}
OBJECTS = tuple(OBJECT_SHAPES)


@contextlib.contextmanager
def _quiet_empty_prefix_warning() -> Iterator[None]:
    """Attaching with an empty prefix is intended here: the original names are kept."""
    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if "empty prefix" not in message and previous is not None:
            previous(message)

    mujoco.set_mju_user_warning(handler)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _add_moving_base(mount: mujoco.MjsBody) -> None:
    """Six unlimited joints on the mount body, in the original's order (tx, ty, tz, rx, ry, rz).

    Ranges are declared but not enforced, as in MuJoCo 2.0, where ``limited`` defaulted to false;
    ``autolimits`` would otherwise turn the declared range into a limit. The joints get the first
    hand's names; the second hand's get its suffix when its template is attached.
    """
    for axis in BASE_AXES:
        mount.add_joint(
            name=names.hand_joint(axis.name),
            type=mujoco.mjtJoint.mjJNT_SLIDE if axis.kind == "slide" else mujoco.mjtJoint.mjJNT_HINGE,
            axis=axis.axis,
            damping=[axis.damping, 0.0, 0.0],
            range=[-1.0, 1.0],
            limited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )


def _add_base_actuators(spec: mujoco.MjSpec, hand: int) -> None:
    for axis in BASE_AXES:
        actuator = spec.add_actuator(
            name=names.hand_actuator(axis.name, hand),
            target=names.hand_joint(axis.name, hand),
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )
        # set one by one: array fields passed to the constructor corrupt memory in mujoco 4.0.1
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.gainprm = [axis.gain] + [0.0] * 9
        actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        actuator.biasprm = [0.0, -axis.stiffness] + [0.0] * 8
        actuator.ctrlrange = [-1.0, 1.0]
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE


def _add_object(spec: mujoco.MjSpec, shape: ObjectShape, role: str, index: int, pos: Vec3) -> None:
    """The ``index``-th object (``role=OBJECT``) or its goal marker (``TARGET``): a free body.

    The marker copies the object's shape without contacts (group 2, half transparent) and is
    moved to the goal only for rendering, as in the original.
    """
    is_target = role == TARGET
    body = spec.worldbody.add_body(name=names.body(role, index))
    _place(body, pos, shape.start_euler)
    geom = body.add_geom(name=names.body(role, index), type=shape.geom_type, size=list(shape.size))
    geom.material = names.material(role)
    geom.condim = 4
    if is_target:
        geom.group, geom.contype, geom.conaffinity = 2, 0, 0
    elif shape.density is not None:
        geom.density = shape.density
    if shape.hidden_size is not None and not is_target:
        hidden = body.add_geom(name=names.hidden_geom(role, index), type=shape.geom_type, size=list(shape.hidden_size))
        hidden.material = names.material(names.HIDDEN)
        hidden.condim, hidden.contype, hidden.conaffinity, hidden.mass = 4, 0, 0, 0.0
    alpha = 0.5 if is_target else 1.0
    body.add_site(name=names.site(role, "center", index), size=[0.01, 0.01, 0.01], rgba=[1, 0, 0, 0])
    if shape.end_sites is not None:
        for end, z, rgba in (("top", 1.0, [1, 0, 0, alpha]), ("bottom", -1.0, [0, 1, 0, alpha])):
            site_pos = [0, 0, z * shape.end_sites]
            body.add_site(name=names.site(role, end, index), pos=site_pos, size=[0.0081] * 3, rgba=rgba)
    joint = body.add_freejoint(name=names.free_joint(role, index))
    joint.damping = [0.01, 0.0, 0.0]  # (linear, quadratic, cubic) in mujoco 4


def _place(body: mujoco.MjsBody, pos: Vec3, euler: Vec3) -> None:
    """Pose a body as MJCF's ``pos`` and ``euler`` would, so the compiler converts it exactly."""
    body.pos = np.asarray(pos, dtype=np.float64)
    body.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
    body.alt.euler = np.asarray(euler, dtype=np.float64)


def _compose(layout: SceneLayout, object_name: str) -> mujoco.MjModel:
    if object_name not in OBJECT_SHAPES:
        raise ValueError(f"unknown object {object_name!r}; known objects: {', '.join(OBJECTS)}")
    source = hand_scene_file(object_name)
    spec = mujoco.MjSpec.from_file(str(source))
    # Native CCD changes contact points enough that the authors' trajectories diverge in a few
    # steps; MuJoCo 2.0, which produced them, had none.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_NATIVECCD
    # the second hand's spec, which the composed spec refers to until it is compiled
    template = _add_second_hand_and_objects(spec, layout, source, object_name) if len(layout.hands) > 1 else None
    if layout.view is not None:
        _dress(spec, layout.view)
    model = spec.compile()
    del template
    return model


def _add_second_hand_and_objects(spec: mujoco.MjSpec, layout: SceneLayout, source, object_name: str) -> mujoco.MjSpec:
    """Hand mounts, hand 2, the objects and the base actuators; returns hand 2's spec to keep alive."""
    if layout.floor_z is not None:
        floor = spec.geom(names.FLOOR_GEOM)
        floor.pos = np.array([floor.pos[0], floor.pos[1], layout.floor_z])

    spec.delete(spec.body(OBJECT))
    spec.delete(spec.body(TARGET))

    # hand 2 comes from a second copy of the file; it is finished there before it is attached,
    # since elements added to an attached body are freed twice by mujoco 4.0.1
    template = mujoco.MjSpec.from_file(str(source))
    with _quiet_empty_prefix_warning():
        for index, mount_pose in enumerate(layout.hands):
            owner = spec if index == 0 else template
            mount = owner.body(HAND_MOUNT)
            _place(mount, mount_pose.pos, mount_pose.euler)
            if layout.moving_bases:
                _add_moving_base(mount)
            if index > 0:
                spec.worldbody.add_frame().attach_body(mount, "", hand_suffix(index))

    shape = OBJECT_SHAPES[object_name]
    for index, start in enumerate(layout.object_starts):
        for role in ROLES:
            _add_object(spec, shape, role, index, start)

    if layout.moving_bases:
        # action layout of the original: [40:46] hand 2's base, then [46:52] hand 1's base
        for index in reversed(range(len(layout.hands))):
            _add_base_actuators(spec, index)
    return template


# a light grey sky fading to grey at the horizon, and a two-tone grey checker floor
SKY_TOP, SKY_HORIZON = (0.93, 0.94, 0.96), (0.66, 0.68, 0.72)
FLOOR_LIGHT, FLOOR_DARK = (0.56, 0.56, 0.55), (0.47, 0.47, 0.46)
FLOOR_HALF_SIZE = 4.0  # metres each way from the scene's centre
# from above and from behind the cameras: the shadows fall on the floor beyond the hands, in view
KEY_LIGHT_DIRECTION = (0.5, 0.2, -1.0)
KEY_LIGHT_DIFFUSE, HEADLIGHT_AMBIENT = (0.65, 0.65, 0.65), (0.25, 0.25, 0.25)


def _dress(spec: mujoco.MjSpec, view: View) -> None:
    """The view's camera, floor, sky and shadows: rendering only.

    The floor is a plane geom of the world body without contacts (contype and conaffinity 0). A
    body of its own would be simpler, but every body adds its applied force (6 numbers) to the
    integration state, and the stored states of demonstrations would no longer fit.
    """
    for texture in spec.textures:
        if texture.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
            texture.builtin = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
            texture.rgb1, texture.rgb2 = list(SKY_TOP), list(SKY_HORIZON)
    light = spec.light(names.KEY_LIGHT)
    light.castshadow, light.diffuse, light.dir = True, list(KEY_LIGHT_DIFFUSE), list(KEY_LIGHT_DIRECTION)
    spec.visual.headlight.ambient = list(HEADLIGHT_AMBIENT)  # grey, not black, shadows

    spec.add_texture(
        name=names.BACKDROP_TEXTURE,
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=list(FLOOR_LIGHT),
        rgb2=list(FLOOR_DARK),
        width=256,
        height=256,
    )
    material = spec.add_material(name=names.BACKDROP_MATERIAL)
    textures = [""] * int(mujoco.mjtTextureRole.mjNTEXROLE)
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = names.BACKDROP_TEXTURE
    material.textures = textures
    # a checker texture holds 2 x 2 squares; texuniform repeats it per metre
    material.texrepeat = [0.5 / view.floor_tile] * 2
    material.texuniform = True
    material.specular, material.shininess, material.reflectance = 0.1, 0.1, 0.0

    centre = np.asarray(view.camera.lookat, dtype=np.float64)
    floor_z = spec.geom(names.FLOOR_GEOM).pos[2] if view.floor_z is None else view.floor_z
    floor = spec.worldbody.add_geom(
        name=names.BACKDROP,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[FLOOR_HALF_SIZE, FLOOR_HALF_SIZE, 0.1],
        pos=[centre[0], centre[1], floor_z],
    )
    floor.material = names.BACKDROP_MATERIAL
    floor.contype, floor.conaffinity = 0, 0

    position, quaternion = view.camera.pose()
    spec.worldbody.add_camera(name=names.VIEW_CAMERA, pos=position, quat=quaternion, fovy=view.camera.fovy)


@functools.lru_cache(maxsize=32)
def _compiled(layout: SceneLayout, object_name: str) -> mujoco.MjModel:
    with _quiet_empty_prefix_warning(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*empty prefix.*")
        return _compose(layout, object_name)


def build_model(layout: SceneLayout, object_name: str) -> mujoco.MjModel:
    """A fresh compiled model of the scene (compiled once per process, then copied)."""
    return _compiled(layout, object_name).__copy__()
