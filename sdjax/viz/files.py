"""The sdjax output files the viewer opens, and their ``kind`` field.

Every sdjax output file is an ``.npz`` with a 0-d string array ``kind`` naming its layout (writers: pass
``kind=np.array("grasps")`` to ``np.savez``). Files without ``kind`` are recognised by their keys. Arrays:

``kind = "grasps"`` (object canonical frame, metres / radians)
  qpos (G, 33)            [t (3), 6-D rotation = first two columns of R (6), 24 joints in MultiDex order]
  object_name (G,) str    object of each grasp (resolved by `sdjax.viz.assets.object_mesh`)
  success (G,) bool       optional physics verdict
  penetration_mm (G,)     optional max penetration depth, millimetres
  trajectory (G, S, 27)   optional denoising states x_T..x_0 (S = T + 1) in the model's UR frame, *denormalised*:
                          [t (3), joints (24)]; the rotation is the final grasp's (qpos[:, 3:9]), t_canon = R t.
                          (G, S, 33) is also accepted: whole qpos per step, canonical frame.
  hand str                optional hand name for `sdjax.robots.load_hand` (default "shadowhand")
``kind = "arm"`` (Franka Panda, 7 joints)
  qpos (E, T, 7)          joint trajectories, radians
  scene_id (E,)           optional scene id of each trajectory
  scene_points (E, N, 3)  optional scene point cloud per trajectory (or (N, 3) shared), metres
  scene_colors            optional (E, N, 3) / (N, 3) uint8 colours
  goal (E, 3)             optional end-effector goal positions
  trajectory (E, S, T, 7) optional denoising states of the trajectories
``kind = "path"`` (2-D paths over the floor)
  path (E, T, 2)          xy waypoints, metres
  scene_points (N, 3)     scene point cloud (or (E, N, 3)); scene_colors (N, 3) uint8 optional
  height (H, W)           optional floor height map; height_bounds (4,) = (xmin, xmax, ymin, ymax)
  start, goal (E, 2)      optional; trajectory (E, S, T, 2) optional denoising states
``kind = "pose"`` / ``"motion"`` (bodies)
  vertices (E, V, 3) for a pose, (E, T, V, 3) for a motion, metres; faces (F, 3) int
  params (E, D) / (E, T, D) optional body parameters (SMPL-X etc.; shown as numbers only)
  scene_points, scene_colors optional as for paths; trajectory (E, S, V, 3) optional denoising states (pose)

Loading validates shapes and raises ValueError naming the bad key and the expected shape.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

__all__ = ["KINDS", "load_result", "infer_kind", "validate", "save_result"]

KINDS = ("grasps", "arm", "path", "pose", "motion")


def infer_kind(arrays: Mapping[str, np.ndarray]) -> str:
    """The ``kind`` of a result: its ``kind`` entry, else guessed from its keys and shapes."""
    if "kind" in arrays:
        k = str(np.asarray(arrays["kind"]).reshape(()))
        if k not in KINDS:
            raise ValueError(f"kind: expected one of {KINDS}, got {k!r}")
        return k
    if "path" in arrays:
        return "path"
    if "vertices" in arrays and "faces" in arrays:
        return "motion" if np.asarray(arrays["vertices"]).ndim == 4 else "pose"
    if "qpos" in arrays:
        q = np.asarray(arrays["qpos"])
        if q.shape[-1] == 33:
            return "grasps"
        if q.shape[-1] == 7:
            return "arm"
    raise ValueError(f"cannot tell the kind of this result (keys {sorted(arrays)}); add kind = one of {KINDS}")


def _need(a: Mapping, key: str, kind: str) -> np.ndarray:
    if key not in a:
        raise ValueError(f"{kind} file: missing {key!r}; keys are {sorted(a)}")
    return np.asarray(a[key])


def _shape(name: str, x: np.ndarray, ndim: int, last: int | None, expect: str) -> None:
    if x.ndim != ndim or (last is not None and x.shape[-1] != last):
        raise ValueError(f"{name}: expected {expect}, got {x.shape}")
    if x.dtype.kind == "f" and not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: contains NaN or inf")


def validate(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Check a result's arrays against its kind's layout (module docstring); returns a plain dict with ``kind``."""
    a = {k: np.asarray(v) for k, v in arrays.items()}
    kind = infer_kind(a)
    a["kind"] = np.array(kind)
    if kind == "grasps":
        q = _need(a, "qpos", kind)
        _shape("qpos", q, 2, 33, "(G, 33)")
        g = len(q)
        names = _need(a, "object_name", kind)
        if names.shape != (g,):
            raise ValueError(f"object_name: expected ({g},), got {names.shape}")
        a["object_name"] = names.astype(str)
        for key in ("success", "penetration_mm"):
            if key in a and a[key].shape != (g,):
                raise ValueError(f"{key}: expected ({g},), got {a[key].shape}")
        if "success" in a:
            a["success"] = a["success"].astype(bool)
        if "trajectory" in a:
            tr = a["trajectory"]
            if tr.ndim != 3 or tr.shape[0] != g or tr.shape[2] not in (27, 33):
                raise ValueError(f"trajectory: expected ({g}, S, 27) or ({g}, S, 33), got {tr.shape}")
    elif kind == "arm":
        q = _need(a, "qpos", kind)
        _shape("qpos", q, 3, 7, "(E, T, 7)")
        if "trajectory" in a:
            _shape("trajectory", a["trajectory"], 4, 7, "(E, S, T, 7)")
    elif kind == "path":
        p = _need(a, "path", kind)
        _shape("path", p, 3, 2, "(E, T, 2)")
        if "trajectory" in a:
            _shape("trajectory", a["trajectory"], 4, 2, "(E, S, T, 2)")
    else:
        v = _need(a, "vertices", kind)
        _shape("vertices", v, 3 if kind == "pose" else 4, 3, "(E, V, 3)" if kind == "pose" else "(E, T, V, 3)")
        f = _need(a, "faces", kind)
        _shape("faces", f, 2, 3, "(F, 3)")
        if f.size and (f.min() < 0 or f.max() >= v.shape[-2]):
            raise ValueError(f"faces: indices must lie in [0, {v.shape[-2]}), got [{f.min()}, {f.max()}]")
    if "scene_points" in a:
        sp = a["scene_points"]
        if sp.ndim not in (2, 3) or sp.shape[-1] != 3:
            raise ValueError(f"scene_points: expected (N, 3) or (E, N, 3), got {sp.shape}")
    return a


def load_result(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read and validate an sdjax output ``.npz``. Raises FileNotFoundError / ValueError with the reason."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such result file: {path}")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return validate(arrays)


def save_result(path: str | os.PathLike, kind: str, /, **arrays) -> None:
    """Write a result ``.npz`` with its ``kind`` (validated first). ``path`` and ``kind`` are positional only, so
    a path result's own ``path`` array can be passed by name: ``save_result(f, "path", path=xy, ...)``."""
    a = validate({"kind": np.array(kind), **arrays})
    np.savez(os.fspath(path), **a)
