"""Grasps made in simulation: the palm is placed next to an object lying along x, and the fingers close under the
protocol's own PD with the object free (damped) -- the settled hand pose relative to the object is a grasp.

Used by the tests (hand-made pass/fail cases) and by ``evals/bench_grasp_eval.py`` (its fixed grasp set). The root
placement is calibrated for the default ``shadowhand`` (Adroit) model, whose palm surface lies at y = -0.0111 m and
whose palm centre is 0.495 m along the root's z axis; the palm faces -y, the fingers wrap around the x axis.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sdjax.geometry.rotations import matrix_to_rot6d
from sdjax.sim._common import ObjectWrench
from sdjax.sim._mujoco_backend import initial_state
from sdjax.sim._protocol import SCENEDIFFUSER, GraspProtocol
from sdjax.sim._scene import build_grasp_scene

CLOSE_TARGETS = dict(FFJ3=1.4, FFJ2=1.2, FFJ1=1.0, MFJ3=1.4, MFJ2=1.2, MFJ1=1.0, RFJ3=1.4, RFJ2=1.2, RFJ1=1.0,
                     LFJ3=1.4, LFJ2=1.2, LFJ1=1.0, THJ5=0.6, THJ4=1.2, THJ3=0.0, THJ2=-0.3, THJ1=0.8)
"""Closing PD targets (rad) of the finger joints (MultiDex names); the other joints stay at 0."""

PALM_Y = -0.0111  # m, palm surface in the Adroit root frame
PALM_Z = 0.495  # m, palm centre along the Adroit root z axis


def close_grasp(hand, obj, *, half_width: float, shift=(0.0, 0.0, 0.0), closure: float = 1.0, frames: int = 300,
                ramp: int = 150, protocol: GraspProtocol = SCENEDIFFUSER, min_contacts: int = 8) -> np.ndarray:
    """Close the hand around ``obj`` in C MuJoCo and return the grasp as a (33,) qpos in the object frame.

    Args:
      hand: HandModel (the default ``shadowhand``). obj: SimObject-like, elongated along x, centred at the origin.
      half_width: m, the object's extent along -y from its axis (the palm starts 2 mm from it).
      shift: (3,) m added to the hand root start position (e.g. along the object's axis).
      closure: factor on ``CLOSE_TARGETS`` (1 = the calibrated closure).
      frames: frames simulated; the PD targets ramp linearly from open to closed over ``ramp`` frames so the fingers
        cage the object instead of knocking it away. The thumb starts rotated away (no initial contact).
    Returns:
      (33,) [t (m), 6-D rotation, 24 joints (rad)] of the hand relative to the object's final pose.
    Raises:
      RuntimeError: the hand starts in contact, or fewer than ``min_contacts`` contacts hold the object at the end.
    """
    sc = build_grasp_scene(hand, obj, protocol)
    m = sc.model
    names = list(hand.joint_names)
    start = np.zeros(30)
    start[:3] = np.array([0.0, -PALM_Y + half_width + 0.002, -PALM_Z]) + np.asarray(shift, float)
    start[6 + names.index("THJ5")], start[6 + names.index("THJ4")] = -0.6, 1.2
    target = start.copy()
    for k, v in CLOSE_TARGETS.items():
        target[6 + names.index(k)] = closure * v
    d = initial_state(sc, sc.to_sim(start))
    if d.ncon:
        raise RuntimeError(f"close_grasp: the open hand already touches the object ({d.ncon} contacts)")
    qa, va = sc.obj_qpos_adr, sc.obj_dof_adr
    wrench = ObjectWrench(protocol, sc.obj_mass, sc.obj_com, sc.obj_inertia, sc.obj_volume)
    for f in range(frames):
        a = min(1.0, f / ramp)
        d.ctrl[sc.ctrl_of_dof] = sc.to_sim((1 - a) * start + a * target)
        for _ in range(protocol.substeps):
            d.xfrc_applied[sc.obj_body] = wrench(d.qpos[qa:qa + 7].tolist(), d.qvel[va:va + 6].tolist(), -1)
            mujoco.mj_step(m, d)
    if d.ncon < min_contacts:
        raise RuntimeError(f"close_grasp: closing did not cage the object ({d.ncon} < {min_contacts} contacts)")
    base = m.body("sim_base").id  # hand root pose relative to the object: T_obj^-1 T_hand
    Ro, po = d.xmat[sc.obj_body].reshape(3, 3), d.xpos[sc.obj_body]
    Rh, ph = d.xmat[base].reshape(3, 3), d.xpos[base]
    joints = sc.from_sim(d.qpos[sc.hand_qpos_adr])[6:]
    return np.concatenate([Ro.T @ (ph - po), np.asarray(matrix_to_rot6d(Ro.T @ Rh)), joints])


def perturb_grasps(grasps: np.ndarray, n: int, seed: int, *, trans_scale: float = 0.01, joint_scale: float = 0.25,
                   levels=(0.0, 0.5, 1.0, 2.0)) -> np.ndarray:
    """``n`` perturbed copies of ``grasps`` (K, 33): row i perturbs grasp ``i % K`` with Gaussian noise of std
    ``level * trans_scale`` (m) on the translation and ``level * joint_scale`` (rad) on the 22 finger joints, with
    ``level = levels[(i // K) % len(levels)]`` (level 0 = the grasp itself). Deterministic in ``seed``.
    """
    g = np.asarray(grasps, np.float64)
    if g.ndim != 2 or g.shape[1] != 33 or len(g) == 0:
        raise ValueError(f"grasps: expected (K, 33) with K >= 1, got {g.shape}")
    rng = np.random.default_rng(seed)
    K = len(g)
    out = g[np.arange(n) % K].copy()
    lev = np.asarray(levels, float)[(np.arange(n) // K) % len(levels)]
    out[:, :3] += lev[:, None] * trans_scale * rng.normal(size=(n, 3))
    out[:, 11:] += lev[:, None] * joint_scale * rng.normal(size=(n, 22))
    return out
