"""Frames, rotations and the Euler-angle convention: the one home of docs/conventions.md#frames
and docs/conventions.md#attitude-and-euler-angles.

- navigation frame n: local-level ENU (east, north, up);
- body frame b: FLU (forward, left, up), as ROS REP-103;
- attitude: unit quaternion q_b^n = [w, x, y, z] (scalar first) or DCM C_b^n;
- marine Euler angles (radians inside the code): heading psi in [0, 2 pi),
  clockwise from true north; pitch theta positive bow up; roll phi positive
  starboard down, with ``C_b^n = Rz(pi/2 - psi) @ Ry(-theta) @ Rx(phi)``.

All functions are vectorized over leading axes.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_pi(angle):
    """Wrap an angle [rad] to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % TWO_PI - np.pi


def wrap_2pi(angle):
    """Wrap an angle [rad] to [0, 2 pi)."""
    return np.asarray(angle) % TWO_PI


def wrap_180(angle_deg):
    """Wrap an angle [deg] to [-180, 180)."""
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0


def wrap_360(angle_deg):
    """Wrap an angle [deg] to [0, 360)."""
    return np.asarray(angle_deg) % 360.0


def rot_x(a):
    """Right-handed elementary rotation of a vector about x by a [rad]; shape (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a):
    """Right-handed elementary rotation of a vector about y by a [rad]."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a):
    """Right-handed elementary rotation of a vector about z by a [rad]."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def skew(v):
    """Cross-product matrix [v x] of v, shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


def euler_to_dcm(heading, pitch, roll):
    """C_b^n from marine Euler angles [rad]."""
    return rot_z(np.pi / 2 - np.asarray(heading)) @ rot_y(-np.asarray(pitch)) @ rot_x(roll)


def dcm_to_euler(C):
    """Marine Euler angles [rad] (heading in [0, 2 pi)) from C_b^n, shape (..., 3, 3)."""
    C = np.asarray(C, dtype=float)
    pitch = np.arctan2(C[..., 2, 0], np.hypot(C[..., 2, 1], C[..., 2, 2]))
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    heading = wrap_2pi(np.arctan2(C[..., 0, 0], C[..., 1, 0]))
    return heading, pitch, roll


def quat_normalize(q):
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_multiply(p, q):
    """Hamilton product p * q of [w, x, y, z] quaternions."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], -1)


def quat_conjugate(q):
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_dcm(q):
    """Rotation matrix of a unit quaternion [w, x, y, z] (q_b^n -> C_b^n)."""
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def dcm_to_quat(C):
    """Unit quaternion [w, x, y, z] with w >= 0 of a rotation matrix (Shepperd's method)."""
    C = np.asarray(C, dtype=float)
    shape = C.shape[:-2]
    C = C.reshape(-1, 3, 3)
    tr = np.trace(C, axis1=1, axis2=2)
    cand = np.stack([tr, C[:, 0, 0], C[:, 1, 1], C[:, 2, 2]], -1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((C.shape[0], 4))
    for i in range(4):
        m = k == i
        if not np.any(m):
            continue
        c = C[m]
        if i == 0:
            s = np.sqrt(1 + tr[m]) * 2
            q[m] = np.stack([s / 4, (c[:, 2, 1] - c[:, 1, 2]) / s, (c[:, 0, 2] - c[:, 2, 0]) / s,
                             (c[:, 1, 0] - c[:, 0, 1]) / s], -1)
        elif i == 1:
            s = np.sqrt(1 + c[:, 0, 0] - c[:, 1, 1] - c[:, 2, 2]) * 2
            q[m] = np.stack([(c[:, 2, 1] - c[:, 1, 2]) / s, s / 4, (c[:, 0, 1] + c[:, 1, 0]) / s,
                             (c[:, 0, 2] + c[:, 2, 0]) / s], -1)
        elif i == 2:
            s = np.sqrt(1 + c[:, 1, 1] - c[:, 0, 0] - c[:, 2, 2]) * 2
            q[m] = np.stack([(c[:, 0, 2] - c[:, 2, 0]) / s, (c[:, 0, 1] + c[:, 1, 0]) / s, s / 4,
                             (c[:, 1, 2] + c[:, 2, 1]) / s], -1)
        else:
            s = np.sqrt(1 + c[:, 2, 2] - c[:, 0, 0] - c[:, 1, 1]) * 2
            q[m] = np.stack([(c[:, 1, 0] - c[:, 0, 1]) / s, (c[:, 0, 2] + c[:, 2, 0]) / s,
                             (c[:, 1, 2] + c[:, 2, 1]) / s, s / 4], -1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return quat_normalize(q).reshape(*shape, 4)


def euler_to_quat(heading, pitch, roll):
    """q_b^n [w, x, y, z] from marine Euler angles [rad]."""
    return dcm_to_quat(euler_to_dcm(heading, pitch, roll))


def quat_to_euler(q):
    """Marine Euler angles [rad] from q_b^n [w, x, y, z]."""
    return dcm_to_euler(quat_to_dcm(q))


def rotvec_to_quat(v):
    """Quaternion of the rotation vector v [rad] (axis times angle)."""
    v = np.asarray(v, dtype=float)
    ang = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * ang
    # sin(x/2)/x, with its series below 1e-8
    k = np.where(ang > 1e-8, np.sin(half) / np.where(ang > 1e-8, ang, 1.0), 0.5 - ang**2 / 48)
    return np.concatenate([np.cos(half), k * v], -1)


def level_from_specific_force(f):
    """Pitch and roll [rad] from a specific force f^b (FLU) at rest, shape (..., 3)."""
    f = np.asarray(f, dtype=float)
    pitch = np.arctan2(f[..., 0], np.hypot(f[..., 1], f[..., 2]))
    roll = np.arctan2(f[..., 1], f[..., 2])
    return pitch, roll


def level_field(m_b, pitch, roll):
    """The field m^b (FLU) expressed in the level heading frame: Ry(-theta) Rx(phi) m^b."""
    R = rot_y(-np.asarray(pitch)) @ rot_x(roll)
    return np.einsum("...ij,...j->...i", R, np.asarray(m_b, dtype=float))


def tilt_compensated_heading(m_b, pitch, roll, declination=0.0):
    """Heading [rad, 0..2 pi] from a calibrated field m^b (FLU), attitude [rad] and declination.

    ``psi = atan2(m^h_y, m^h_x) + D`` with ``m^h = Ry(-theta) Rx(phi) m^b`` and D
    the magnetic declination (east positive): the result is a true heading.
    """
    mh = level_field(m_b, pitch, roll)
    return wrap_2pi(np.arctan2(mh[..., 1], mh[..., 0]) + declination)


MOUNT_PRESETS: dict[str, np.ndarray] = {
    # sensor-to-body rotations C_s^b for sensors whose axes are ...
    "flu": np.eye(3),                                             # forward, left, up
    "frd": np.diag([1.0, -1.0, -1.0]),                            # forward, right, down
    "rfu": np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),  # right, fwd, up
}


#: navigation and body frames of other conventions, as rotations of vectors into ours (each its own
#: inverse except NWU's): a NED vector -> ENU (x and y swapped, z negated), NWU -> ENU (a quarter turn
#: about up: north -> y, west -> -x), FRD body -> FLU (y and z negated; = C_s^b of an FRD sensor)
C_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
C_ENU_NWU = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
C_FLU_FRD = MOUNT_PRESETS["frd"].copy()


def mount_matrix(spec) -> np.ndarray:
    """Sensor-to-body rotation from a preset name or a 3x3 matrix; checked orthonormal."""
    if isinstance(spec, str):
        key = spec.lower()
        if key not in MOUNT_PRESETS:
            raise ValueError(f"unknown mounting preset {spec!r} (known: {', '.join(MOUNT_PRESETS)})")
        return MOUNT_PRESETS[key].copy()
    R = np.asarray(spec, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("mounting matrix must be a 3x3 proper rotation")
    return R
