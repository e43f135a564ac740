"""Kinematic finger closing: after the energy optimisation, curl the fingers onto the object until they touch it.

The energy's K contact points pull only a few links to the surface; the other phalanges hang where the annealing
left them. The physics test then squeezes only the joints whose links touch the object, so a grasp with two or
three touching links is usually unbalanced and the squeeze throws the object out. Closing, in the spirit of
GraspIt!'s auto-grasp, moves every closing joint (the flexion joints of the four fingers, and THJ4, THJ2, THJ1 of
the thumb) by ``step`` rad per iteration towards its upper limit for as long as no link it carries (its own link
and every link below it in the tree) comes within ``margin`` m of the object surface (SDF of the hand surface
points); a joint that is blocked stays where it is. This is a fixed number of iterations inside the same jit as
the optimisation (a ``lax.scan``), per grasp.

Its effect on the physics pass rate is measured by ``evals/synth_probe.py`` (variants ``*close*``, 48 candidates per
object, C MuJoCo, protocol ``scenediffuser``); the numbers are in docs/results/synth_probe.json and docs/data.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.data.sdf import sdf_value
from sdjax.robots import Kinematics, fk, link_points, pose_to_qpos33, qpos33_to_pose

# MultiDex joint names that close the hand when increased (flexion of each finger, thumb opposition and flexion).
CLOSING_JOINTS = ("FFJ3", "FFJ2", "FFJ1", "MFJ3", "MFJ2", "MFJ1", "RFJ3", "RFJ2", "RFJ1", "LFJ3", "LFJ2", "LFJ1",
                  "THJ4", "THJ2", "THJ1")


def closing_masks(kin: Kinematics, joint_names) -> tuple[np.ndarray, np.ndarray]:
    """Host-side closing data of a hand.

    Args:
      kin: the hand's kinematics.
      joint_names: (Q,) MultiDex joint names in q order (``HandModel.joint_names``).
    Returns:
      close_joint: (Q,) float32, 1 for the joints in ``CLOSING_JOINTS`` that the hand has, else 0.
      carried: (Q, L) float32, 1 where link l is the link joint q moves or one of its descendants.
    """
    Q, L = len(joint_names), len(kin.parents)
    qlink = np.full(Q, -1)
    for li, js in enumerate(kin.link_joints):
        for j in js:
            qlink[kin.jnt_q_index[j]] = li
    carried = np.zeros((Q, L), np.float32)
    for qi in range(Q):
        for li in range(L):
            a = li
            while a >= 0 and a != qlink[qi]:
                a = kin.parents[a]
            carried[qi, li] = float(a >= 0 and qlink[qi] >= 0)
    close_joint = np.asarray([float(n in CLOSING_JOINTS) for n in joint_names], np.float32)
    return close_joint, carried


def close_fingers(kin: Kinematics, close_joint: jax.Array, carried: jax.Array, sdf, qpos: jax.Array, *,
                  steps: int, step: float = 0.02, margin: float = 0.002) -> jax.Array:
    """Curl the closing joints of one grasp onto the object (see module docstring).

    Args:
      kin: hand kinematics (its surface points are the touch test).
      close_joint: (Q,) 1 for closing joints.  carried: (Q, L) links each joint moves (``closing_masks``).
      sdf: the object's ``SDFGrid`` (object frame, negative inside).
      qpos: (33,) grasp in the object frame.
      steps: iterations (static); each moves a free closing joint by ``step`` rad, clipped at its upper limit.
      margin: m, a link closer than this to the surface blocks every joint that carries it.
    Returns:
      (33,) the grasp with the closing joints advanced; root pose and other joints unchanged.
    """
    t, R, q = qpos33_to_pose(qpos)
    num_links = carried.shape[1]
    dist = jax.vmap(lambda p: sdf_value(sdf, p))

    def body(q, _):
        pos, rot = fk(kin, t, R, q)
        pts, _ = link_points(kin, pos, rot)
        link_min = jax.ops.segment_min(dist(pts), kin.point_link, num_segments=num_links)  # (L,), +inf if no pts
        blocked = jnp.any((carried > 0) & (link_min[None, :] < margin), axis=1)
        q = q + step * close_joint * (~blocked).astype(q.dtype)
        return jnp.where(close_joint > 0, jnp.minimum(q, kin.upper), q), None

    q, _ = jax.lax.scan(body, q, None, length=steps)
    return pose_to_qpos33(t, R, q)
