"""The composed scenes reproduce the original models' physics and layout."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401

HAND_JOINTS = [
    "WRJ1",
    "WRJ0",
    "FFJ3",
    "FFJ2",
    "FFJ1",
    "FFJ0",
    "MFJ3",
    "MFJ2",
    "MFJ1",
    "MFJ0",
    "RFJ3",
    "RFJ2",
    "RFJ1",
    "RFJ0",
    "LFJ4",
    "LFJ3",
    "LFJ2",
    "LFJ1",
    "LFJ0",
    "THJ4",
    "THJ3",
    "THJ2",
    "THJ1",
    "THJ0",
]
BASE = [f"base_{a}" for a in ("tx", "ty", "tz", "rx", "ry", "rz")]
# the moving bases of the spec (../shared/spec/environments.md): actuator gain g and stiffness k
# (force = g ctrl - k q), and the joint's damping (400 for the slides, 100 for the hinges)
SPEC_BASE_AXES = {
    "base_tx": (100, 500, 400),
    "base_ty": (100, 500, 400),
    "base_tz": (40, 500, 400),
    "base_rx": (500, 700, 100),
    "base_ry": (200, 1000, 100),
    "base_rz": (200, 1000, 100),
}


def model_of(env_id):
    return gym.make(env_id).unwrapped.model


def joint_names(model):
    return [model.joint(i).name for i in range(model.njnt)]


def test_joint_order_fixed_hands():
    names = joint_names(model_of("EggHandOver-v0"))
    expected = [f"robot0:{j}" for j in HAND_JOINTS] + [f"robot0:{j}_2" for j in HAND_JOINTS]
    assert names == expected + ["object:joint", "target:joint"]


def test_joint_order_moving_hands_two_objects():
    names = joint_names(model_of("TwoEggCatchUnderArm-v0"))
    hand1 = [f"robot0:{j}" for j in BASE + HAND_JOINTS]
    hand2 = [f"robot0:{j}_2" for j in BASE + HAND_JOINTS]
    assert names == hand1 + hand2 + ["object:joint", "target:joint", "object:joint_2", "target:joint_2"]


def test_actuator_layout_moving_hands():
    model = model_of("BlockCatchUnderarm-v0")
    names = [model.actuator(i).name for i in range(model.nu)]
    assert names[0] == "robot0:A_WRJ1" and names[20] == "robot0:A_WRJ1_2"
    assert names[40:46] == [f"robot0:A_{b}_2" for b in BASE]
    assert names[46:52] == [f"robot0:A_{b}" for b in BASE]


def test_physics_options_and_native_ccd_off():
    for env_id in ("EggHandOver-v0", "PenCatchOverarm-v0", "PenSpin-v0"):
        model = model_of(env_id)
        assert model.opt.timestep == 0.002 and model.opt.iterations == 20
        assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
        assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
        assert model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
        assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_NATIVECCD


def test_moving_base_joints_are_unlimited_with_the_original_actuators():
    model = model_of("EggCatchUnderarm-v0")
    for suffix in ("", "_2"):
        for name, (gain, stiffness, damping) in SPEC_BASE_AXES.items():
            joint = model.joint(f"robot0:{name}{suffix}")
            kind = mujoco.mjtJoint.mjJNT_SLIDE if name.startswith("base_t") else mujoco.mjtJoint.mjJNT_HINGE
            assert int(model.jnt_type[joint.id]) == int(kind)
            assert not model.jnt_limited[joint.id]
            np.testing.assert_array_equal(model.jnt_range[joint.id], [-1, 1])
            assert model.dof_damping[joint.dofadr[0]] == damping
            actuator = model.actuator(f"robot0:A_{name}{suffix}")
            assert actuator.gainprm[0] == gain
            np.testing.assert_array_equal(actuator.biasprm[:3], [0, -stiffness, 0])
            np.testing.assert_array_equal(actuator.ctrlrange, [-1, 1])


def test_mount_poses_and_masses():
    model = model_of("EggCatchUnderarmHard-v0")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xpos[model.body("robot0:hand mount").id], [1, 1.65, 0.35])
    np.testing.assert_allclose(data.xpos[model.body("robot0:hand mount_2").id], [1, -0.30, 0.35])
    mount = model.body("robot0:hand mount").id
    assert model.body_subtreemass[mount] == pytest.approx(5.011)
    assert model.body_mass[mount] == pytest.approx(0.1)
    assert model.body_mass[model.body("object").id] == pytest.approx(0.1508, abs=1e-4)
    for env_id, mass in (("BlockHandOver-v0", 0.0709), ("PenHandOver-v0", 0.0424)):
        other = model_of(env_id)
        assert other.body_mass[other.body("object").id] == pytest.approx(mass, abs=1e-4)


def test_facing_hands():
    """Hand 2 is turned to face hand 1: its palm lies between the mounts, not beyond."""
    model = model_of("EggHandOver-v0")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    palm1, palm2 = data.xpos[model.body("robot0:palm").id], data.xpos[model.body("robot0:palm_2").id]
    assert 0.25 < palm2[1] < palm1[1] < 1.25


def test_contact_rules():
    model = model_of("TwoBlockCatchUnderArm-v0")
    hand_geoms = [i for i in range(model.ngeom) if model.geom(i).name.startswith("robot0:C_")]
    assert hand_geoms and all(model.geom_contype[i] == 1 and model.geom_conaffinity[i] == 0 for i in hand_geoms)
    for name in ("target", "target_2"):
        geom = model.geom(name)
        assert (geom.contype[0], geom.conaffinity[0], geom.group[0]) == (0, 0, 2)
        assert model.geom_rgba[geom.id][3] == 0.5 or model.mat_rgba[model.geom_matid[geom.id]][3] == 0.5
    for name in ("object", "object_2"):
        assert model.geom(name).condim[0] == 4
    assert model.geom("floor0").pos[2] == -1.0
    # two hands never touch: 19 explicit finger pairs per hand and no filter exceptions
    assert model.npair == 38


def test_pen_has_end_sites():
    model = model_of("PenCatchUnderarm-v0")
    np.testing.assert_array_equal(model.site("object:top").pos, [0, 0, 0.1])
    np.testing.assert_array_equal(model.site("object:bottom").pos, [0, 0, -0.1])


def _variants():
    from dexterity.envs.families import FAMILIES

    return [(family, obj) for family, definition in FAMILIES.items() for obj in definition.objects]


@pytest.mark.parametrize("family, obj", _variants())
def test_the_view_adds_a_camera_and_a_floor_but_changes_no_physics(family, obj):
    """The same scene composed without its view has the same sizes and steps to the same bits."""
    import dataclasses

    from dexterity.envs.families import FAMILIES
    from dexterity.envs.names import BACKDROP, VIEW_CAMERA
    from dexterity.envs.registry import TASKS
    from dexterity.envs.scenes import build_model

    env_id = next(i for i, s in TASKS.items() if (s.family, s.object) == (family, obj))
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)  # objects settled in the hands: contacts from the first step
    bare = build_model(dataclasses.replace(FAMILIES[family].layout, view=None), obj)
    integration = mujoco.mjtState.mjSTATE_INTEGRATION
    sizes = ("nq", "nv", "nu", "na", "nbody", "njnt", "nmocap", "npair", "nexclude")
    assert [getattr(env.model, s) for s in sizes] == [getattr(bare, s) for s in sizes]
    assert mujoco.mj_stateSize(env.model, integration) == mujoco.mj_stateSize(bare, integration)
    assert env.model.camera(VIEW_CAMERA).id >= 0 and bare.ncam == env.model.ncam - 1
    floor = env.model.geom(BACKDROP)
    assert (floor.contype[0], floor.conaffinity[0], floor.bodyid[0]) == (0, 0, 0)
    assert floor.type[0] == mujoco.mjtGeom.mjGEOM_PLANE

    state = np.empty(mujoco.mj_stateSize(env.model, integration))
    mujoco.mj_getState(env.model, env.data, state, integration)
    viewed, plain = env.data, mujoco.MjData(bare)
    mujoco.mj_setState(bare, plain, state, integration)
    rng = np.random.default_rng(0)
    contacts = 0
    for _ in range(40):
        plain.ctrl[:] = viewed.ctrl[:] = rng.uniform(-1, 1, bare.nu) * 0.5
        mujoco.mj_step(env.model, viewed, nstep=20)
        mujoco.mj_step(bare, plain, nstep=20)
        contacts += viewed.ncon
        assert floor.id not in viewed.contact.geom[: viewed.ncon]
        np.testing.assert_array_equal(viewed.qpos, plain.qpos)
        np.testing.assert_array_equal(viewed.qvel, plain.qvel)
        assert viewed.ncon == plain.ncon
    assert contacts > 0  # the hands and objects touched, the floor never
