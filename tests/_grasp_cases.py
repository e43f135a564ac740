"""Hand-made grasp cases shared by the grasp-test suites (C MuJoCo and MJX).

The grasp that must pass is made in simulation (``sdjax.sim._handmade``): the palm is placed against a cylinder, the
fingers close under the protocol's own PD with the object free (damped), and the settled pose is the grasp.
``opened`` (fingers straightened) and ``away`` (moved 5 cm) must fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from sdjax.geometry.rotations import matrix_to_rot6d
from sdjax.sim._handmade import CLOSE_TARGETS, close_grasp as _close_grasp  # noqa: F401 (re-exported)

CYL_RADIUS = 0.025


@dataclasses.dataclass
class _Obj:
    """Minimal SimObject stand-in (same fields the simulator reads)."""

    name: str
    hulls: list
    volume: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    points: np.ndarray
    normals: np.ndarray


def make_object(mesh: trimesh.Trimesh, name: str) -> _Obj:
    pts, fi = trimesh.sample.sample_surface(mesh, 4096, seed=0)
    return _Obj(name, [(np.asarray(mesh.vertices), np.asarray(mesh.faces))], float(mesh.volume),
                1000.0 * float(mesh.volume), np.asarray(mesh.center_mass), 1000.0 * np.asarray(mesh.moment_inertia),
                np.asarray(pts), np.asarray(mesh.face_normals[fi]))


def cylinder_object() -> _Obj:
    m = trimesh.creation.cylinder(radius=CYL_RADIUS, height=0.12, sections=24)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # axis along x
    return make_object(m, "cylinder")


def cylinder_with_far_piece() -> _Obj:
    """The test cylinder plus a second collision piece, a 1 cm cube 0.3 m away along +z (out of the hand's reach): a
    second piece bucket for the same grasps."""
    cyl = cylinder_object()
    far = trimesh.creation.box((0.01, 0.01, 0.01)).apply_translation((0.0, 0.0, 0.3))
    return dataclasses.replace(cyl, name="cylinder_and_cube",
                               hulls=cyl.hulls + [(np.asarray(far.vertices), np.asarray(far.faces))])


def get_hand():
    from sdjax.robots import load_hand

    return load_hand("shadowhand")


def q30_to_qpos33(q30_multidex: np.ndarray) -> np.ndarray:
    from sdjax.geometry.rotations import euler_xyz_to_matrix

    R = np.asarray(euler_xyz_to_matrix(np.asarray(q30_multidex[3:6])))
    return np.concatenate([q30_multidex[:3], np.asarray(matrix_to_rot6d(R)), q30_multidex[6:]])


def close_grasp(hand, obj, frames: int = 300, ramp: int = 150) -> np.ndarray:
    """The closed grasp of the test cylinder (``sdjax.sim._handmade.close_grasp``), qpos33 in the object frame."""
    return _close_grasp(hand, obj, half_width=CYL_RADIUS, frames=frames, ramp=ramp)


def away(closed):
    """The closed hand moved 5 cm away from the object along the palm's outward side (+y of the hand frame).

    The fingers cage the cylinder, so no 5 cm move is contact-free; along +y the palm leaves the object and the
    fingertips, which wrap it, are dragged through it (the initial state penetrates; the grasp must still fail).
    """
    from sdjax.geometry.rotations import rot6d_to_matrix

    q = closed.copy()
    q[:3] += 0.05 * np.asarray(rot6d_to_matrix(closed[3:9]))[:, 1]
    return q



def opened(closed: np.ndarray) -> np.ndarray:
    """The closed grasp with every finger joint straightened (0 rad); the wrist is kept."""
    q = closed.copy()
    q[9:] = 0.0
    q[9:11] = closed[9:11]
    return q


def four_cases(closed: np.ndarray) -> np.ndarray:
    """(4, 33): the closed grasp, ``opened``, ``away`` and the closed grasp lifted 12 mm along the normal of the
    cylinder's axis (a different contact set); the first three must pass, fail, fail."""
    lifted = closed.copy()
    lifted[:3] += np.array([0.0, 0.0, 0.012])
    return np.stack([closed, opened(closed), away(closed), lifted])
