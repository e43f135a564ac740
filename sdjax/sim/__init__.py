"""sdjax.sim: physics grasp evaluation in C MuJoCo and MJX (same protocol, same verdicts).

>>> v = evaluate_grasps(hand, obj, qpos33, protocol="scenediffuser", backend="mujoco")
>>> v.success.mean()
"""

from sdjax.sim._evaluate import (
    GraspVerdicts,
    agreement_rate,
    evaluate_grasps,
    evaluate_grasps_multi,
    failure_phases,
    phase_counts,
    shared_padding,
    verdicts_from_trajectories,
)
from sdjax.sim._padding import HullPadding
from sdjax.sim._pool import MujocoTestPool, PendingVerdicts
from sdjax.sim._protocol import DIRECTION_NAMES, DIRECTIONS, PRESETS, SCENEDIFFUSER, STRICT, GraspProtocol, get_protocol
from sdjax.sim._scene import GraspScene, build_grasp_scene

__all__ = [
    "DIRECTIONS",
    "DIRECTION_NAMES",
    "PRESETS",
    "SCENEDIFFUSER",
    "STRICT",
    "GraspProtocol",
    "GraspScene",
    "GraspVerdicts",
    "agreement_rate",
    "build_grasp_scene",
    "evaluate_grasps",
    "evaluate_grasps_multi",
    "failure_phases",
    "phase_counts",
    "HullPadding",
    "MujocoTestPool",
    "PendingVerdicts",
    "shared_padding",
    "get_protocol",
    "verdicts_from_trajectories",
]
