"""C MuJoCo backend: one grasp per ``mj_step`` loop, a process pool over CPU cores for batches."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from sdjax.sim._common import ObjectWrench, phase_of_frame, squeeze_step
from sdjax.sim._scene import GraspScene


def initial_state(scene: GraspScene, q30: np.ndarray) -> mujoco.MjData:
    """MjData with the hand at ``q30`` (30,), the object at the identity pose, zero velocity, after mj_forward."""
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = 0.0
    d.qpos[scene.obj_qpos_adr + 3] = 1.0
    d.qpos[scene.hand_qpos_adr] = q30
    mujoco.mj_forward(m, d)
    return d


def hand_points_world(scene: GraspScene, d: mujoco.MjData):
    """(P, 3) hand surface points and (P, 3) outward normals in world coordinates for the current ``d``."""
    R = d.geom_xmat[scene.pt_geom].reshape(-1, 3, 3)
    p = d.geom_xpos[scene.pt_geom] + np.einsum("pij,pj->pi", R, scene.pt_local)
    n = np.einsum("pij,pj->pi", R, scene.nrm_local)
    return p, n


def squeeze_signal(scene: GraspScene, d: mujoco.MjData, tree: cKDTree | None = None) -> np.ndarray:
    """(30,) ``s = sum_i n_i^T J_i`` over hand points within ``squeeze_contact_dist`` of the object (origin pose)."""
    m = scene.model
    p, n = hand_points_world(scene, d)
    tree = tree or cKDTree(scene.obj_points)
    dist, _ = tree.query(p)
    s = np.zeros(m.nv)
    jacp = np.zeros((3, m.nv))
    for i in np.where(dist < scene.protocol.squeeze_contact_dist)[0]:
        mujoco.mj_jac(m, d, jacp, None, p[i], int(scene.pt_body[i]))
        s += n[i] @ jacp
    return s[scene.hand_dof_adr]


def initial_penetration(d: mujoco.MjData) -> float:
    """Deepest hand-object contact penetration (m, >= 0) in the current state (all contacts are hand-object)."""
    if d.ncon == 0:
        return 0.0
    return float(max(0.0, -np.min(d.contact.dist[: d.ncon])))


def run_one(scene: GraspScene, q30: np.ndarray, tree: cKDTree | None = None, early_exit: bool = False,
            wrench=None) -> dict:
    """Run the protocol for one grasp ``q30`` (30,) in C MuJoCo.

    Args:
      early_exit: stop at the end of the first load phase whose displacement fails the pass rule (the verdict is
        then already known: about 60 % of synthesized candidates fail the first push, so a filter runs about 1.5x
        fewer frames); the frames not simulated are NaN in ``frame_pos`` while ``finite`` stays True.
      wrench: ``(obj_q, obj_v, phase) -> (6,)`` object wrench per substep (default: the scene's ``ObjectWrench``;
        ``evals/bench_mujoco_wrench.py`` passes the array form to time the two).
    Returns:
      dict with ``targets`` (30,), ``init_penetration`` (m), ``frame_pos`` (num_frames + 1, 3) object origin after
      each frame (row 0 = start), ``finite`` (bool), ``frames_run`` (int).
    """
    pr = scene.protocol
    m = scene.model
    d = initial_state(scene, q30)
    pen = initial_penetration(d)
    s = squeeze_signal(scene, d, tree)
    targets = q30 + squeeze_step(s, scene.finger_mask, pr.squeeze_delta)
    d.ctrl[scene.ctrl_of_dof] = targets
    qa, va = scene.obj_qpos_adr, scene.obj_dof_adr
    ob = scene.obj_body
    frame_pos = np.zeros((pr.num_frames + 1, 3))
    frame_pos[0] = d.qpos[qa:qa + 3]
    finite = True
    frames_run = pr.num_frames
    phase_start = pr.settle_frames
    wrench = wrench or ObjectWrench(pr, scene.obj_mass, scene.obj_com, scene.obj_inertia, scene.obj_volume)
    qpos, qvel, xfrc = d.qpos, d.qvel, d.xfrc_applied  # views into d, valid for its lifetime
    step = mujoco.mj_step
    for frame in range(pr.num_frames):
        phase = int(phase_of_frame(frame, pr))
        for _ in range(pr.substeps):
            xfrc[ob] = wrench(qpos[qa:qa + 7].tolist(), qvel[va:va + 6].tolist(), phase)
            step(m, d)
        frame_pos[frame + 1] = d.qpos[qa:qa + 3]
        if not np.all(np.isfinite(d.qpos)):
            finite = False
            frame_pos[frame + 1:] = np.nan
            frames_run = frame + 1
            break
        if early_exit and frame + 1 == phase_start + pr.phase_frames:  # end of a load phase
            if not np.linalg.norm(frame_pos[frame + 1] - frame_pos[phase_start]) < pr.max_displacement:
                frame_pos[frame + 2:] = np.nan
                frames_run = frame + 1
                break
            phase_start = frame + 1
    return dict(targets=targets, init_penetration=pen, frame_pos=frame_pos, finite=finite, frames_run=frames_run)


def _run_chunk(scene: GraspScene, q30: np.ndarray, early_exit: bool = False) -> list[dict]:
    tree = cKDTree(scene.obj_points)
    return [run_one(scene, q, tree, early_exit) for q in q30]


def stack_results(res: list[dict], num_frames: int):
    """``run_one`` results as the arrays ``verdicts_from_trajectories`` takes: frame_pos (B, F + 1, 3), init_pen (B,),
    targets (B, 30) in the simulator convention, finite (B,)."""
    if not res:
        return np.zeros((0, num_frames + 1, 3)), np.zeros(0), np.zeros((0, 30)), np.zeros(0, bool)
    return (np.stack([r["frame_pos"] for r in res]), np.array([r["init_penetration"] for r in res]),
            np.stack([r["targets"] for r in res]), np.array([r["finite"] for r in res], bool))


def run_batch(scene: GraspScene, q30: np.ndarray, workers: int | None = None, early_exit: bool = False) -> list[dict]:
    """Run ``run_one`` for every row of ``q30`` (B, 30); ``workers`` processes (default: CPU count, 1 = in-process)."""
    q30 = np.asarray(q30, np.float64)
    B = len(q30)
    workers = min(workers or os.cpu_count() or 1, max(B, 1))
    if workers <= 1 or B <= 1:
        return _run_chunk(scene, q30, early_exit)
    chunks = np.array_split(np.arange(B), workers)
    ctx = mp.get_context("spawn")  # never fork a process that has initialised JAX
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        futs = [ex.submit(_run_chunk, scene, q30[idx], early_exit) for idx in chunks]
        out = []
        for f in futs:
            out.extend(f.result())
    return out
