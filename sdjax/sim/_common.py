"""Math shared by both backends, written once for an array module ``xp`` (numpy for C MuJoCo, jax.numpy for MJX).

* ``qpos33_to_sim``: MultiDex qpos (t, 6-D rotation, 24 joints) -> the scene's 30 hand DoF (t, Euler XYZ, joints).
* ``object_xfrc``: the object's external wrench per step (damping + load), as ``xfrc_applied`` (force, torque) at COM.
* ``ObjectWrench``: the same wrench in plain Python floats, for C MuJoCo's per-substep loop (numpy's per-call overhead
  made ``object_xfrc`` cost about 100 us a substep, twice the ``mj_step`` it feeds).
* ``squeeze_step``: Adam's first step on the original squeeze loss, given ``s = sum_i n_i^T J_i``.
"""

from __future__ import annotations

import numpy as np

from sdjax.sim._protocol import DIRECTIONS, GraspProtocol


def qpos33_to_sim(qpos33: np.ndarray) -> np.ndarray:
    """(B, 33) MultiDex qpos -> (B, 30) [tx, ty, tz, rx, ry, rz, 24 joints] with R = Rx(rx) Ry(ry) Rz(rz).

    Raises:
      ValueError: wrong shape or non-finite values.
    """
    from sdjax.geometry.rotations import matrix_to_euler_xyz, rot6d_to_matrix
    import jax

    q = np.asarray(qpos33, np.float64)
    if q.ndim != 2 or q.shape[1] != 33:
        raise ValueError(f"qpos33: expected (B, 33), got {q.shape}")
    if not np.all(np.isfinite(q)):
        bad = np.where(~np.all(np.isfinite(q), axis=1))[0]
        raise ValueError(f"qpos33: non-finite values in rows {bad[:10].tolist()}")
    R = np.asarray(jax.vmap(rot6d_to_matrix)(q[:, 3:9]), np.float64)
    eul = np.asarray(jax.vmap(matrix_to_euler_xyz)(R), np.float64)
    return np.concatenate([q[:, :3], eul, q[:, 9:]], axis=1)


def _quat_to_mat(xp, qt):
    w, x, y, z = qt[0], qt[1], qt[2], qt[3]
    return xp.stack([
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def object_xfrc(xp, protocol: GraspProtocol, obj_q, obj_v, phase, mass, com, inertia, volume):
    """External wrench on the object for one step, as MuJoCo ``xfrc_applied`` (force, torque about the COM).

    Args:
      xp: numpy or jax.numpy.
      obj_q: (7,) free-joint qpos (origin position, quaternion wxyz).
      obj_v: (6,) free-joint qvel (origin linear velocity in world, angular velocity in the body frame).
      phase: int, -1 while settling, else 0..5 indexing ``DIRECTIONS``.
      mass: kg.  com: (3,) COM in the object frame.  inertia: (3, 3) about COM, object frame.  volume: m^3.
    Returns:
      (6,) [force (N), torque (N m)] in world coordinates, applied at the COM.

    Damping: ``-lin_damping * m * v_com`` and ``-ang_damping * I_world @ w`` (PhysX rigid-body damping as forces).
    Load ``push``: ``force_per_volume * V`` N along the phase direction at the body origin, i.e. the same force at the
    COM plus the torque ``(p_origin - p_com) x F``. Load ``gravity``: ``m * g`` along the direction at the COM.
    """
    R = _quat_to_mat(xp, obj_q[3:7])
    w = R @ obj_v[3:6]
    c = R @ com
    v_com = obj_v[0:3] + xp.cross(w, c)
    f = -protocol.lin_damping * mass * v_com
    tau = -protocol.ang_damping * (R @ (inertia @ (R.T @ w)))
    dirs = xp.asarray(np.concatenate([np.zeros((1, 3)), np.asarray(DIRECTIONS)]))
    d = dirs[phase + 1]
    if protocol.load == "push":
        F = protocol.force_per_volume * volume * d
        tau = tau + xp.cross(-c, F)
    else:
        F = mass * protocol.gravity * d
    return xp.concatenate([f + F, tau])


class ObjectWrench:
    """``object_xfrc(np, ...)`` for one object and protocol, evaluated in plain Python floats.

    C MuJoCo calls it once per substep (5,000 times per ``scenediffuser`` test). ``object_xfrc`` with numpy spends
    about 100 us a call on array overhead, against 50-60 us for the ``mj_step`` itself on the 2-core CPU; this
    version does the same arithmetic on scalars (a few us). It uses ``R^T (R w_body) = w_body`` to skip one
    rotation, so it equals ``object_xfrc`` to float rounding, not bit for bit (``tests/test_sim_grasp.py``).

    Args (as ``object_xfrc``): protocol; mass (kg); com (3,) in the object frame; inertia (3, 3) about the COM in the
    object frame; volume (m^3).
    Call: ``wrench(obj_q, obj_v, phase)`` with obj_q (7,) and obj_v (6,) sequences (free-joint qpos / qvel) and
    phase -1..5; returns a list of 6 floats [force (N), torque (N m)] in world coordinates at the COM.
    """

    def __init__(self, protocol: GraspProtocol, mass, com, inertia, volume):
        self.a = -float(protocol.lin_damping) * float(mass)
        self.b = -float(protocol.ang_damping)
        self.com = tuple(float(x) for x in np.asarray(com, np.float64).reshape(3))
        self.inertia = tuple(tuple(float(x) for x in row) for row in np.asarray(inertia, np.float64).reshape(3, 3))
        self.push = protocol.load == "push"
        scale = protocol.force_per_volume * float(volume) if self.push else float(mass) * protocol.gravity
        self.loads = ((0.0, 0.0, 0.0),) + tuple(tuple(scale * float(x) for x in d) for d in DIRECTIONS)

    def __call__(self, obj_q, obj_v, phase: int) -> list[float]:
        qw, qx, qy, qz = obj_q[3], obj_q[4], obj_q[5], obj_q[6]
        r00, r01, r02 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)
        r10, r11, r12 = 2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)
        r20, r21, r22 = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)
        vx, vy, vz, bx, by, bz = obj_v[0], obj_v[1], obj_v[2], obj_v[3], obj_v[4], obj_v[5]
        wx, wy, wz = r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz, r20 * bx + r21 * by + r22 * bz
        px, py, pz = self.com
        cx, cy, cz = r00 * px + r01 * py + r02 * pz, r10 * px + r11 * py + r12 * pz, r20 * px + r21 * py + r22 * pz
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self.inertia
        jx, jy, jz = i00 * bx + i01 * by + i02 * bz, i10 * bx + i11 * by + i12 * bz, i20 * bx + i21 * by + i22 * bz
        b, a = self.b, self.a
        Fx, Fy, Fz = self.loads[phase + 1]
        tx = b * (r00 * jx + r01 * jy + r02 * jz)
        ty = b * (r10 * jx + r11 * jy + r12 * jz)
        tz = b * (r20 * jx + r21 * jy + r22 * jz)
        if self.push:  # the load acts at the origin: torque (o - c) x F = F x c
            tx, ty, tz = tx + Fy * cz - Fz * cy, ty + Fz * cx - Fx * cz, tz + Fx * cy - Fy * cx
        return [a * (vx + wy * cz - wz * cy) + Fx, a * (vy + wz * cx - wx * cz) + Fy, a * (vz + wx * cy - wy * cx) + Fz,
                tx, ty, tz]


def squeeze_step(s, finger_mask, delta: float, eps: float = 1e-8):
    """Adam's first step (lr ``delta``) on the original loss: ``delta * s / (|s| + eps)`` on finger DoF, else 0.

    Args:
      s: (..., 30) ``sum_i n_i^T J_i`` over contacting hand points (root 6 + 24 joints).
      finger_mask: (30,) bool.
    """
    return delta * s / (abs(s) + eps) * finger_mask


def phase_of_frame(frame, protocol: GraspProtocol):
    """-1 for settle frames, then k = 0..5 for the k-th load direction (integer arithmetic, works on arrays)."""
    k = (frame - protocol.settle_frames) // protocol.phase_frames
    return k * (frame >= protocol.settle_frames) - (frame < protocol.settle_frames)
