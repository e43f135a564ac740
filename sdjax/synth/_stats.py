"""Statistics of a synthesized grasp dataset: counts, pass rates, joint diversity, penetration."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["dataset_statistics", "grasp_penetration", "grasp_penetration_sdf"]


@jax.jit
def _hand_points(kin, q33):
    """(g, P, 3) hand surface points of object-frame grasps ``q33`` (g, 33); one program per chunk size."""
    from sdjax.robots import hand_points, qpos33_to_pose

    return jax.vmap(lambda x: hand_points(kin, *qpos33_to_pose(x))[0])(q33)


def _per_grasp_depth(hand, qpos: np.ndarray, chunk: int, depth_fn) -> np.ndarray:
    """(G,) ``depth_fn((g, P, 3) hand surface points)`` over chunks of ``chunk`` object-frame grasps (G, 33).

    Every chunk is padded to ``chunk`` rows (the padding's depths are dropped), so that one compiled program serves
    every object and every dataset size: assembling the 58-object dataset compiled it twice per object before."""
    from sdjax.robots import build_kinematics

    q = np.asarray(qpos, np.float32)
    if q.ndim != 2 or q.shape[1] != 33:
        raise ValueError(f"qpos: expected (G, 33), got {q.shape}")
    if len(q) == 0:
        return np.zeros(0)
    kin = build_kinematics(hand)
    out = []
    for i in range(0, len(q), chunk):
        qi = q[i:i + chunk]
        pad = np.concatenate([qi, np.repeat(qi[-1:], chunk - len(qi), axis=0)])
        out.append(np.asarray(depth_fn(np.asarray(_hand_points(kin, jnp.asarray(pad)))))[:len(qi)])
    return np.concatenate(out)


def grasp_penetration(hand, obj, qpos: np.ndarray, *, chunk: int = 64) -> np.ndarray:
    """Per-grasp penetration (m) by SceneDiffuser's metric: max signed nearest-point depth of the hand surface points
    (``sdjax.robots.hand_points``) against the object's first 4096 surface points with normals.

    Args:
      hand: HandModel. obj: SimObject (object frame). qpos: (G, 33) object-frame grasps.
    Returns:
      (G,) m (negative when the whole hand is outside).
    """
    from sdjax.tasks.grasp_metrics import penetration_depth

    return _per_grasp_depth(hand, qpos, chunk, lambda hp: penetration_depth(hp, obj.points, obj.normals))


def grasp_penetration_sdf(hand, obj, qpos: np.ndarray, *, chunk: int = 64) -> np.ndarray:
    """Per-grasp max depth (m) of the hand surface points inside the object by its SDF
    (``sdjax.tasks.grasp_metrics.sdf_penetration_depth``): ``grasp_penetration`` without the nearest-point rule's
    false depths at the edges of flat-faced objects.

    Args:
      hand: HandModel. obj: SimObject (object frame, with ``sdf``). qpos: (G, 33) object-frame grasps.
    Returns:
      (G,) m (negative when the whole hand is outside).
    """
    from sdjax.tasks.grasp_metrics import sdf_penetration_depth

    return _per_grasp_depth(hand, qpos, chunk, lambda hp: sdf_penetration_depth(hp, obj.sdf))


def dataset_statistics(ds, penetration: np.ndarray | None = None,
                       penetration_sdf: np.ndarray | None = None) -> dict:
    """Summary of a candidate dataset (``GraspDataset`` with ``success_scenediffuser``).

    Args:
      ds: all candidates with verdicts.
      penetration: (G,) m per candidate (``grasp_penetration``), or None; only validated rows are used.
      penetration_sdf: (G,) m per candidate (``grasp_penetration_sdf``), or None: adds ``penetration_sdf_mm``.
    Returns:
      dict: objects, candidates, grasps_total (validated), grasps_per_object {name: n}, grasps_per_object_min,
      candidate_pass_rate, strict_pass_rate (over all candidates), strict_pass_rate_of_validated,
      diversity_rad (``grasp_metrics.diversity`` over validated grasps), joint_std_rad (24,) per-joint std over all
      validated grasps pooled, penetration_mm (mean over validated), penetration_mm_max.
    """
    from sdjax.tasks.grasp_metrics import diversity

    if ds.success_scenediffuser is None:
        raise ValueError("dataset has no success_scenediffuser verdicts")
    s = np.asarray(ds.success_scenediffuser, bool)
    st = np.zeros_like(s) if ds.success_strict is None else np.asarray(ds.success_strict, bool)
    names = np.asarray(ds.object_name).astype(str)
    objs = sorted(set(names))
    per = {o: int(np.sum(s & (names == o))) for o in objs}
    per_cand = {o: int(np.sum(names == o)) for o in objs}
    joints = ds.qpos[:, 9:]
    out = dict(objects=len(objs), candidates=int(len(s)), grasps_total=int(s.sum()), grasps_per_object=per,
               candidates_per_object=per_cand, grasps_per_object_min=int(min(per.values())) if per else 0,
               candidate_pass_rate=float(s.mean()) if len(s) else float("nan"),
               strict_pass_rate=float(st.mean()) if len(s) else float("nan"),
               strict_pass_rate_of_validated=float(st[s].mean()) if s.any() else float("nan"),
               diversity_rad=diversity(joints, s, names),
               joint_std_rad=[float(v) for v in joints[s].std(axis=0)] if s.any() else [])
    if penetration is not None and s.any():
        p = np.asarray(penetration, np.float64)[s]
        out["penetration_mm"] = float(1000.0 * p.mean())
        out["penetration_mm_max"] = float(1000.0 * p.max())
    else:
        out["penetration_mm"] = float("nan")
        out["penetration_mm_max"] = float("nan")
    if penetration_sdf is not None:
        out["penetration_sdf_mm"] = (float(1000.0 * np.asarray(penetration_sdf, np.float64)[s].mean()) if s.any()
                                     else float("nan"))
    return out
