"""sdjax's own grasp dataset format (npz + json metadata) and its "UR" canonicalised training view.

A grasp record is a hand pose next to a rotated object:

* ``qpos`` (33,): hand root translation t (3, m), hand root rotation R_h as 6-D (its first two columns,
  ``[R_h[:, 0], R_h[:, 1]]``), and the 24 joint angles (rad) in MultiDex order (WRJ2, WRJ1, FFJ4..1, MFJ4..1,
  RFJ4..1, LFJ5, LFJ4..1, THJ5..1);
* ``object_rot_mat`` R_o (3, 3): the object sits at the origin rotated by R_o, i.e. its points are ``R_o @ o``;
* ``object_name``: a library name (``sdjax.data.objects``) or a MultiDex name.

In world coordinates a hand-frame point h is at ``R_h h + t`` and an object-frame point o at ``R_o o``.

Frames (all rigid re-expressions of the same scene, so every hand-object distance is preserved):

* object frame (``to_object_frame``): R_o' = I, R_h' = R_o^T R_h, t' = R_o^T t.
* UR view (``to_ur``), what SceneDiffuser trains on: the hand rotation becomes the identity and the object turns
  instead. Multiplying the scene by R_h^T on the left: hand point ``R_h^T (R_h h + t) = h + R_h^T t`` and object point
  ``R_h^T R_o o``, hence R_h' = I, t' = R_h^T t, R_o' = R_h^T R_o. The model's vector is x = [t', joints] (27,).
  Back to the object frame: R_h = R_o'^T, t = R_o'^T t'  (``from_ur``).

File layout (``save_grasp_dataset``): one ``.npz`` with ``qpos`` (G, 33) float64, ``object_rot_mat`` (G, 3, 3)
float64, ``object_name`` (G,) unicode, optional ``success_scenediffuser`` / ``success_strict`` (G,) bool physics
verdicts, and ``metadata_json`` (a JSON string). It loads with ``np.load(path, allow_pickle=False)``.
This module is NumPy-only (no JAX) so the oracle venv can import it.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

__all__ = ["GraspDataset", "make_grasp_dataset", "save_grasp_dataset", "load_grasp_dataset", "to_object_frame",
           "to_ur", "from_ur", "ur_training_view", "rot6d_to_matrix_np", "matrix_to_rot6d_np", "QPOS_DIM",
           "RobustnessLabels", "grasp_keys", "save_robustness", "load_robustness", "match_robustness"]

QPOS_DIM = 33


def rot6d_to_matrix_np(d6: np.ndarray) -> np.ndarray:
    """(..., 6) first two columns -> (..., 3, 3) rotation by Gram-Schmidt (NumPy twin of sdjax.geometry)."""
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    a2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = a2 / np.linalg.norm(a2, axis=-1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=-1)


def matrix_to_rot6d_np(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6) = [R[:, 0], R[:, 1]]."""
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)
class GraspDataset:
    """A set of grasps (NumPy). See the module docstring for the frames.

    Attributes:
      qpos: (G, 33) float64. object_rot_mat: (G, 3, 3) float64. object_name: (G,) str array.
      success_scenediffuser, success_strict: (G,) bool physics verdicts, or None when not evaluated.
      metadata: JSON-serialisable dict (source, command, seed, hand, frame, ...).
    """

    qpos: np.ndarray
    object_rot_mat: np.ndarray
    object_name: np.ndarray
    success_scenediffuser: np.ndarray | None = None
    success_strict: np.ndarray | None = None
    metadata: dict = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.qpos)

    def replace(self, **kw) -> "GraspDataset":
        return dataclasses.replace(self, **kw)

    def select(self, mask_or_index) -> "GraspDataset":
        """Subset by a boolean mask or index array."""
        f = lambda a: None if a is None else a[mask_or_index]  # noqa: E731
        return self.replace(qpos=self.qpos[mask_or_index], object_rot_mat=self.object_rot_mat[mask_or_index],
                            object_name=self.object_name[mask_or_index],
                            success_scenediffuser=f(self.success_scenediffuser), success_strict=f(self.success_strict))

    def counts(self) -> dict[str, int]:
        names, c = np.unique(self.object_name, return_counts=True)
        return {str(n): int(k) for n, k in zip(names, c)}


def make_grasp_dataset(qpos, object_name, object_rot_mat=None, *, success_scenediffuser=None, success_strict=None,
                       metadata: dict | None = None) -> GraspDataset:
    """Validate and build a GraspDataset.

    Args:
      qpos: (G, 33). object_name: (G,) or a single str for all. object_rot_mat: (G, 3, 3), default identity.
      success_*: (G,) bool or None. metadata: JSON-serialisable dict.
    Raises:
      ValueError: wrong shapes, non-finite values, non-rotation matrices, or non-JSON metadata.
    """
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != QPOS_DIM:
        raise ValueError(f"qpos: expected (G, {QPOS_DIM}), got {qpos.shape}")
    g = len(qpos)
    if not np.all(np.isfinite(qpos)):
        raise ValueError(f"qpos: {int(np.sum(~np.isfinite(qpos)))} non-finite values")
    if isinstance(object_name, str):
        object_name = [object_name] * g
    names = np.asarray(object_name).astype(str)
    if names.shape != (g,):
        raise ValueError(f"object_name: expected ({g},), got {names.shape}")
    R = np.broadcast_to(np.eye(3), (g, 3, 3)).copy() if object_rot_mat is None else np.asarray(object_rot_mat,
                                                                                                np.float64)
    if R.shape != (g, 3, 3):
        raise ValueError(f"object_rot_mat: expected ({g}, 3, 3), got {R.shape}")
    err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(initial=0.0)
    if err > 1e-4 or (g and np.any(np.linalg.det(R) < 0)):
        raise ValueError(f"object_rot_mat: not rotation matrices (max |R R^T - I| = {err:.2e})")
    verdicts = {}
    for key, v in (("success_scenediffuser", success_scenediffuser), ("success_strict", success_strict)):
        if v is not None:
            v = np.asarray(v).astype(bool)
            if v.shape != (g,):
                raise ValueError(f"{key}: expected ({g},), got {v.shape}")
        verdicts[key] = v
    metadata = dict(metadata or {})
    try:
        json.dumps(metadata)
    except TypeError as e:
        raise ValueError(f"metadata must be JSON-serialisable: {e}") from None
    return GraspDataset(qpos=qpos, object_rot_mat=R, object_name=names, metadata=metadata, **verdicts)


def save_grasp_dataset(path: str | os.PathLike, ds: GraspDataset) -> Path:
    """Write ``ds`` to ``path`` (.npz, atomically). Returns the path."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"grasp dataset path must end in .npz, got {path}")
    arrays = dict(qpos=ds.qpos, object_rot_mat=ds.object_rot_mat, object_name=np.asarray(ds.object_name, str),
                  metadata_json=np.asarray(json.dumps(ds.metadata)))
    for k in ("success_scenediffuser", "success_strict"):
        if getattr(ds, k) is not None:
            arrays[k] = np.asarray(getattr(ds, k), bool)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path


def load_grasp_dataset(path: str | os.PathLike) -> GraspDataset:
    """Read a dataset written by ``save_grasp_dataset`` (validated)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"grasp dataset {path} not found")
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("qpos", "object_name") if k not in z]
        if missing:
            raise ValueError(f"{path}: not an sdjax grasp dataset, missing {missing} (has {sorted(z.files)})")
        return make_grasp_dataset(
            z["qpos"], z["object_name"], z["object_rot_mat"] if "object_rot_mat" in z else None,
            success_scenediffuser=z["success_scenediffuser"] if "success_scenediffuser" in z else None,
            success_strict=z["success_strict"] if "success_strict" in z else None,
            metadata=json.loads(str(z["metadata_json"])) if "metadata_json" in z else {})


def grasp_keys(object_name, qpos) -> np.ndarray:
    """(G,) 16-hex-digit key of each grasp: BLAKE2b-64 of its object name and its qpos as float64 bytes, so two rows
    share a key only when the object and every bit of the pose agree."""
    import hashlib

    q = np.asarray(qpos, np.float64)
    return np.array([hashlib.blake2b(str(n).encode() + b"\0" + q[i].tobytes(), digest_size=8).hexdigest()
                     for i, n in enumerate(object_name)], dtype="<U16")


@dataclasses.dataclass(frozen=True)
class RobustnessLabels:
    """Per-grasp robustness of some grasps of a dataset (``evals/grasp_robustness_labels.py``).

    Attributes:
      key: (M,) ``grasp_keys`` of the labeled grasps in the object frame (``to_object_frame``, the view training
        reads), how labels find their rows again in any dataset holding them.
      object_name: (M,) their objects.
      robustness: (M,) fraction in [0, 1] of the grasp's noisy re-tests that passed.
      settings: how the labels were made (noise, geometry, number of re-tests, seed), JSON-serialisable.
    """

    key: np.ndarray
    object_name: np.ndarray
    robustness: np.ndarray
    settings: dict

    @classmethod
    def of(cls, ds: "GraspDataset", rows, robustness, settings: dict) -> "RobustnessLabels":
        """Labels ``robustness`` (M,) for rows ``rows`` (M,) of ``ds``."""
        rows = np.asarray(rows)
        return cls(grasp_keys(ds.object_name[rows], ds.qpos[rows]), np.asarray(ds.object_name)[rows],
                   np.asarray(robustness, np.float64), dict(settings))


def save_robustness(path: str | os.PathLike, labels: RobustnessLabels) -> Path:
    """Write ``labels`` to ``path`` (.npz, atomically). Returns the path."""
    path = Path(path)
    r = np.asarray(labels.robustness, np.float64)
    if r.ndim != 1 or len(labels.key) != len(r) or len(labels.object_name) != len(r):
        raise ValueError(f"robustness labels: key, object_name and robustness must be (M,) alike, got "
                         f"{np.shape(labels.key)}, {np.shape(labels.object_name)}, {r.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, key=np.asarray(labels.key, "<U16"), object_name=np.asarray(labels.object_name, str),
                        robustness=r, settings_json=np.asarray(json.dumps(labels.settings, sort_keys=True)))
    os.replace(tmp, path)
    return path


def load_robustness(path: str | os.PathLike) -> RobustnessLabels:
    """Read a file written by ``save_robustness``."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"robustness labels {path} not found (make them with "
                                "`python evals/grasp_robustness_labels.py --dataset DATASET`)")
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("key", "object_name", "robustness", "settings_json") if k not in z]
        if missing:
            raise ValueError(f"{path}: not a robustness label file, missing {missing} (has {sorted(z.files)})")
        return RobustnessLabels(z["key"], z["object_name"], z["robustness"], json.loads(str(z["settings_json"])))


def match_robustness(ds: GraspDataset, labels: RobustnessLabels) -> np.ndarray:
    """(G,) the label of each row of ``ds`` (same object and bit-identical qpos), -1 where the row has none; pass the
    object-frame view (``to_object_frame``) the labels were made on."""
    lut = dict(zip(np.asarray(labels.key).tolist(), np.asarray(labels.robustness, np.float64).tolist()))
    return np.array([lut.get(k, -1.0) for k in grasp_keys(ds.object_name, ds.qpos).tolist()])


def _split(qpos):
    return qpos[:, 0:3], rot6d_to_matrix_np(qpos[:, 3:9]), qpos[:, 9:]


def _join(t, R, joints):
    return np.concatenate([t, matrix_to_rot6d_np(R), joints], axis=1)


def to_object_frame(ds: GraspDataset) -> GraspDataset:
    """Same grasps with the object unrotated: R_h' = R_o^T R_h, t' = R_o^T t, R_o' = I."""
    t, Rh, j = _split(ds.qpos)
    RoT = np.swapaxes(ds.object_rot_mat, 1, 2)
    return ds.replace(qpos=_join(np.einsum("gij,gj->gi", RoT, t), RoT @ Rh, j),
                      object_rot_mat=np.broadcast_to(np.eye(3), ds.object_rot_mat.shape).copy(),
                      metadata={**ds.metadata, "frame": "object"})


def to_ur(ds: GraspDataset) -> GraspDataset:
    """UR view: R_h' = I, t' = R_h^T t, R_o' = R_h^T R_o (see the module docstring)."""
    t, Rh, j = _split(ds.qpos)
    RhT = np.swapaxes(Rh, 1, 2)
    g = len(ds)
    return ds.replace(qpos=_join(np.einsum("gij,gj->gi", RhT, t), np.broadcast_to(np.eye(3), (g, 3, 3)), j),
                      object_rot_mat=RhT @ ds.object_rot_mat, metadata={**ds.metadata, "frame": "ur"})


def from_ur(t_ur: np.ndarray, joints: np.ndarray, object_rot_mat: np.ndarray) -> np.ndarray:
    """Object-frame qpos (G, 33) of UR-frame samples: R_h = R_o^T, t = R_o^T t_ur.

    Args:
      t_ur: (G, 3) translation in the UR frame, m. joints: (G, 24) rad. object_rot_mat: (G, 3, 3) the rotation
        the object cloud was given (R_o').
    """
    RoT = np.swapaxes(np.asarray(object_rot_mat, np.float64), 1, 2)
    return _join(np.einsum("gij,gj->gi", RoT, np.asarray(t_ur, np.float64)), RoT, np.asarray(joints, np.float64))


def ur_training_view(ds: GraspDataset) -> dict[str, np.ndarray]:
    """Arrays SceneDiffuser's grasp model trains on: ``x`` (G, 27) = [t', joints], ``object_rot_mat`` (G, 3, 3)
    (rotate the object cloud as ``pc @ R.T``), ``object_name`` (G,)."""
    ur = to_ur(ds)
    return dict(x=np.concatenate([ur.qpos[:, 0:3], ur.qpos[:, 9:]], axis=1), object_rot_mat=ur.object_rot_mat,
                object_name=ur.object_name)
