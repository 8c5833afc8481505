"""Quaternion arithmetic on arrays of any leading shape (w, x, y, z order, as MuJoCo)."""

from __future__ import annotations

import numpy as np

from dexterity import portable


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b``, broadcasting over leading dimensions."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_from_angle_axis(angle: np.ndarray | float, axis: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` about ``axis`` (normalised here; need not be unit length)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def rotation_distance(q_achieved: np.ndarray, q_desired: np.ndarray) -> np.ndarray:
    """``2 arccos(w(q_a * conj(q_d)))`` in [0, 2 pi].

    The original suite does not fold the double cover (q and -q are the same rotation but
    distance 2 pi apart); published rewards and success flags depend on that, so neither do we.
    """
    a, d = q_achieved, q_desired
    # the real part of a * conj(d), term by term in the product's order (same bits, 5x faster)
    w = a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1] + a[..., 2] * d[..., 2] + a[..., 3] * d[..., 3]
    return 2.0 * portable.arccos(np.clip(w, -1.0, 1.0))


def twist_and_tilt(q_achieved: np.ndarray, q_desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation from the desired to the achieved orientation, split into a twist about the
    object's own z axis and a tilt of that axis (the swing-twist decomposition), each in [0, pi].

    Why: the pen's long axis is its z, and a hand tilts a held pen's axis far more easily than it
    rolls the pen about it, while the paper's success test counts both; an episode that ends with
    the axis aligned and the pen rolled failed at the roll. ``tilt`` is the angle between the two
    z axes; either sign of a quaternion gives the same pair.
    """
    relative = quat_multiply(quat_conjugate(np.asarray(q_desired)), np.asarray(q_achieved))
    w, x, y, z = np.moveaxis(relative, -1, 0)
    twist = 2.0 * portable.arctan2(np.abs(z), np.abs(w))
    tilt = 2.0 * portable.arcsin(np.clip(np.sqrt(x**2 + y**2), 0.0, 1.0))
    return twist, tilt
