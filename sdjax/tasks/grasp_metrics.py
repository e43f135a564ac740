"""Grasp metrics of SceneDiffuser's Table A1 (reference 4.7): success, k-sigma success, diversity, penetration.

Conventions:
  * ``joints``: (G, 24) MultiDex joint angles (rad), i.e. qpos[:, 9:33].
  * ``success``: (G,) bool verdicts from ``sdjax.sim.evaluate_grasps``.
  * ``object_names``: (G,) str, for per-object breakdowns.
  * Penetration: ``penetration_depth`` is the original's nearest-point rule (the paper's column);
    ``sdf_penetration_depth`` measures the same max depth by the object's SDF, which the nearest-point rule
    overstates on flat-faced objects (see its docstring).
  * NaN handling: a rate over an empty set is NaN (JSON ``null``), never 0; the original tables print "0.00" for
    empty k-sigma subsets, which we keep distinguishable as ``n = 0``.
"""

from __future__ import annotations

import functools

import numpy as np


def success_rate(success: np.ndarray) -> float:
    """Fraction of successful grasps; NaN when there are none."""
    s = np.asarray(success, bool)
    return float(s.mean()) if s.size else float("nan")


def ksigma_success(joints: np.ndarray, success: np.ndarray, mu: np.ndarray, sigma: np.ndarray,
                   ks: tuple[int, ...] = (1, 2, 3)) -> dict[int, dict]:
    """Success rate within the subset whose 24 joints all lie in [mu - k sigma, mu + k sigma].

    Args:
      joints: (G, 24) rad.  success: (G,) bool.  mu, sigma: (24,) training-set joint mean and std (rad).
    Returns:
      {k: {"rate": float (NaN if the subset is empty), "n": subset size}}.
    """
    q = np.asarray(joints, np.float64)
    mu, sigma = np.asarray(mu, np.float64), np.asarray(sigma, np.float64)
    if q.ndim != 2 or q.shape[1] != 24 or mu.shape != (24,) or sigma.shape != (24,):
        raise ValueError(f"joints (G, 24), mu (24,), sigma (24,) expected; got {q.shape}, {mu.shape}, {sigma.shape}")
    s = np.asarray(success, bool)
    out = {}
    for k in ks:
        inside = np.all(np.abs(q - mu) <= k * sigma, axis=1)
        n = int(inside.sum())
        out[int(k)] = {"rate": float(s[inside].mean()) if n else float("nan"), "n": n}
    return out


def diversity(joints: np.ndarray, success: np.ndarray, object_names: np.ndarray) -> float:
    """Per-joint population std over successful grasps of each object, averaged over joints then objects (rad).

    Objects with 0 successes are skipped (as in the original); NaN if no object has a success.
    """
    q = np.asarray(joints, np.float64)
    s = np.asarray(success, bool)
    names = np.asarray(object_names)
    per = [q[(names == o) & s].std(axis=0).mean() for o in np.unique(names) if np.any((names == o) & s)]
    return float(np.mean(per)) if per else float("nan")


def penetration_depth(hand_pts: np.ndarray, obj_pts: np.ndarray, obj_normals: np.ndarray) -> np.ndarray:
    """Per-grasp max signed depth of hand surface points inside the object (nearest-point rule), m.

    Each hand point takes the nearest object point (a k-d tree over the object's points, queried on all cores);
    its depth is the distance to it, positive where the point lies on the inner side of that point's normal.

    Args:
      hand_pts: (G, P, 3) hand surface points (world = object frame), m.
      obj_pts, obj_normals: (N, 3) object surface points and outward normals (the first 4096 are used).
    Returns:
      (G,) m; negative when every hand point is outside.
    """
    hp = np.asarray(hand_pts, np.float64)
    if hp.ndim != 3 or hp.shape[-1] != 3:
        raise ValueError(f"hand_pts: expected (G, P, 3), got {hp.shape}")
    if not hp.size:
        return np.zeros(len(hp))
    return nearest_point_depths(hp, obj_pts, obj_normals).max(axis=1)


def nearest_point_depths(hand_pts: np.ndarray, obj_pts: np.ndarray, obj_normals: np.ndarray) -> np.ndarray:
    """(G, P) signed nearest-point depth (m, positive inside) of every hand point (G, P, 3), the rule of
    ``penetration_depth`` against the first 4096 object points."""
    from scipy.spatial import cKDTree

    hp = np.asarray(hand_pts, np.float64)
    op = np.asarray(obj_pts, np.float64)[:4096]
    on = np.asarray(obj_normals, np.float64)[:4096]
    flat = hp.reshape(-1, 3)
    dist, idx = cKDTree(op).query(flat, workers=-1)
    inside = np.einsum("ij,ij->i", op[idx] - flat, on[idx]) > 0
    return np.where(inside, dist, -dist).reshape(hp.shape[:2])


def sdf_penetration_depth(hand_pts: np.ndarray, sdf) -> np.ndarray:
    """Per-grasp max depth of hand surface points inside the object by its signed distance field, m.

    The nearest-point rule of ``penetration_depth`` (the original's metric) signs each hand point by the normal of
    its nearest object sample. Near an edge of a flat-faced object (a can, a box) a point several millimetres outside
    can take a sample across the edge whose normal faces away from it, and counts as inside by its whole distance
    (``evals/grasp_depth_links.py`` measured such points 10-15 mm outside, and the convex hulls of the physics test
    contain none of them). The SDF is signed by the watertight mesh itself, so this depth has no such false positives.

    Args:
      hand_pts: (G, P, 3) hand surface points in the object frame, m.
      sdf: the object's ``sdjax.data.sdf.SDFGrid`` (negative inside).
    Returns:
      (G,) m; negative when every hand point is outside.
    """
    hp = np.asarray(hand_pts, np.float32)
    if hp.ndim != 3 or hp.shape[-1] != 3:
        raise ValueError(f"hand_pts: expected (G, P, 3), got {hp.shape}")
    if not hp.size:
        return np.zeros(len(hp))
    return sdf_point_depths(hp, sdf).max(axis=1)


def sdf_point_depths(hand_pts: np.ndarray, sdf) -> np.ndarray:
    """(G, P) depth (m, positive inside, negative outside) of every hand point (G, P, 3) by the object's SDF."""
    import jax.numpy as jnp

    hp = np.asarray(hand_pts, np.float32)
    flat = hp.reshape(-1, 3)
    n = len(flat)
    flat = np.concatenate([flat, np.zeros((-n % _SDF_CHUNK, 3), np.float32)])
    fn = _sdf_points()
    d = np.concatenate([np.asarray(fn(sdf, jnp.asarray(flat[a:a + _SDF_CHUNK])))
                        for a in range(0, len(flat), _SDF_CHUNK)])[:n]
    return -d.astype(np.float64).reshape(hp.shape[:2])


_SDF_CHUNK = 1 << 16  # points per call: one compiled program whatever the grasp count


@functools.cache
def _sdf_points():
    """The jitted (SDFGrid, (N, 3)) -> (N,) signed distance of many points."""
    import jax

    from sdjax.data.sdf import sdf_value

    return jax.jit(jax.vmap(sdf_value, in_axes=(None, 0)))


def grasp_metrics(joints: np.ndarray, success: np.ndarray, object_names: np.ndarray, *, penetration: np.ndarray | None
                  = None, mu: np.ndarray | None = None, sigma: np.ndarray | None = None,
                  penetration_sdf: np.ndarray | None = None) -> dict:
    """Table-A1 metrics overall and per object.

    Args:
      joints: (G, 24) rad.  success: (G,) bool.  object_names: (G,) str.
      penetration: (G,) m per grasp (``penetration_depth``), optional.
      mu, sigma: (24,) training joint statistics for k-sigma success, optional.
      penetration_sdf: (G,) m per grasp by the object's signed distance field (``sdf_penetration_depth``), optional;
        adds ``penetration_sdf_mm`` beside ``penetration_mm``, overall and per object.
    Returns:
      {"n", "success_rate", "diversity_rad", "penetration_mm" (mean over successful grasps), "ksigma" (if mu/sigma),
       "per_object": {name: {"n", "success_rate", "diversity_rad", "penetration_mm"}}}.
    """
    q = np.asarray(joints, np.float64)
    s = np.asarray(success, bool)
    names = np.asarray(object_names).astype(str)
    if not (len(q) == len(s) == len(names)):
        raise ValueError(f"joints, success, object_names: lengths differ ({len(q)}, {len(s)}, {len(names)})")
    pen = None if penetration is None else np.asarray(penetration, np.float64)
    pen_sdf = None if penetration_sdf is None else np.asarray(penetration_sdf, np.float64)

    def pen_mm(mask, values=pen):
        if values is None or not np.any(mask):
            return float("nan")
        return float(1000.0 * values[mask].mean())

    out = {"n": int(len(s)), "success_rate": success_rate(s), "diversity_rad": diversity(q, s, names),
           "penetration_mm": pen_mm(s)}
    if pen_sdf is not None:
        out["penetration_sdf_mm"] = pen_mm(s, pen_sdf)
    if mu is not None and sigma is not None:
        out["ksigma"] = ksigma_success(q, s, mu, sigma)
    out["per_object"] = {}
    for o in np.unique(names):
        m = names == o
        out["per_object"][str(o)] = {"n": int(m.sum()), "success_rate": success_rate(s[m]),
                                     "diversity_rad": diversity(q[m], s[m], names[m]), "penetration_mm": pen_mm(m & s)}
        if pen_sdf is not None:
            out["per_object"][str(o)]["penetration_sdf_mm"] = pen_mm(m & s, pen_sdf)
    return out
