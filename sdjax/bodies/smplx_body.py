"""SMPL-X as a scene-task body: the 79-D pose vector, posed surface with normals, contact parts, rigid transforms.

This wraps an :class:`sdjax.bodies.smplx.SMPLXModel` so the human-task objectives and metrics
(:mod:`sdjax.tasks.human`) use it the way they use the built-in body: ``smplx_body_vertices(body, x)`` gives the
posed vertices and unit outward normals of one pose, ``body.part_mask`` / ``body.contact_mask`` the contact-part
vertices, ``body.num_vertices`` and ``body.faces`` the mesh.

Pose vector (79,), as SceneDiffuser's (reference 7.1): ``x = [transl 3 (m), global_orient 3 (axis-angle, rad),
betas 10, body_pose 63 (21 joints x axis-angle, rad)]``. Hands, jaw, eyes and expression are not modelled: they take
the SMPL-X defaults (zero PCA coefficients on top of the file's mean hand pose, zero face).

Vertex normals follow the original's contact term: per face the cross product of the two unit edge vectors at the
first vertex, summed over the faces of each vertex, then normalised.

Rigid transforms. SMPL-X rotates about the pelvis, so moving a posed body by (R, t) is not "rotate transl": with the
rest pelvis o(betas) = J_regressor[0] @ v_shaped(betas) (linear in betas, the posed pelvis is transl + o),
R_new = R R(orient) and transl_new = R (transl + o) - o + t (:func:`transform_smplx_poses`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.bodies.smplx import SMPLXModel, load_smplx, smplx_forward

__all__ = ["SMPLX_POSE_DIM", "SMPLX_CONTACT_PARTS", "SMPLXBody", "make_smplx_body", "load_smplx_body",
           "smplx_body_vertices", "smplx_vertex_normals", "pose_vector", "split_pose", "pelvis_offset",
           "transform_smplx_poses", "rotate_smplx_poses_z"]

SMPLX_POSE_DIM = 79
N_BETAS = 10
SMPLX_CONTACT_PARTS = ("back", "gluteus", "L_Hand", "R_Hand", "L_Leg", "R_Leg", "thighs")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class SMPLXBody:
    """An SMPL-X body with its contact parts (a pytree).

    Attributes:
      model: the SMPL-X model (10 betas).
      part_mask: (7, V) bool contact-part membership, rows in ``SMPLX_CONTACT_PARTS`` order.
      pelvis0: (3,) rest pelvis of the mean shape, m. pelvis_betas: (3, 10) its change per unit beta, m.
    """

    model: SMPLXModel
    part_mask: jax.Array
    pelvis0: jax.Array
    pelvis_betas: jax.Array

    @property
    def num_vertices(self) -> int:
        return self.model.num_vertices

    @property
    def faces(self) -> jax.Array:
        return self.model.faces

    @property
    def gender(self) -> str:
        return self.model.gender

    @property
    def contact_mask(self) -> jax.Array:
        """(V,) bool: the vertex belongs to any contact part."""
        return jnp.any(self.part_mask, axis=0)


def make_smplx_body(model: SMPLXModel, segments: dict) -> SMPLXBody:
    """Build an :class:`SMPLXBody` from a model and contact-part vertex ids ``{part: (n,) int}`` (PROX's
    ``body_segments/{part}.json``; every part of ``SMPLX_CONTACT_PARTS`` is required).

    Raises:
      ValueError: a missing part, a model with other than 10 betas, or vertex ids outside [0, V).
    """
    if model.num_betas != N_BETAS:
        raise ValueError(f"SMPL-X body: expected a model with {N_BETAS} betas, got {model.num_betas}")
    missing = [p for p in SMPLX_CONTACT_PARTS if p not in segments]
    if missing:
        raise ValueError(f"SMPL-X body segments: missing parts {missing} (expected {list(SMPLX_CONTACT_PARTS)})")
    V = model.num_vertices
    mask = np.zeros((len(SMPLX_CONTACT_PARTS), V), bool)
    for i, p in enumerate(SMPLX_CONTACT_PARTS):
        ids = np.asarray(segments[p], np.int64)
        if ids.size and (ids.min() < 0 or ids.max() >= V):
            raise ValueError(f"SMPL-X body segment {p!r}: vertex ids must lie in [0, {V}) for this model, got "
                             f"[{ids.min()}, {ids.max()}] (segments and model file from different releases?)")
        mask[i, ids] = True
    jr0 = np.asarray(model.J_regressor[0], np.float64)  # (V,)
    pelvis0 = jr0 @ np.asarray(model.v_template, np.float64)
    pelvis_betas = np.einsum("v,vcb->cb", jr0, np.asarray(model.shapedirs, np.float64))
    dt = model.v_template.dtype
    return SMPLXBody(model=model, part_mask=jnp.asarray(mask), pelvis0=jnp.asarray(pelvis0, dt),
                     pelvis_betas=jnp.asarray(pelvis_betas, dt))


def load_smplx_body(smplx_dir: str, segments: dict, gender: str = "neutral") -> SMPLXBody:
    """``SMPLX_{GENDER}.{npz,pkl}`` under ``smplx_dir`` (12 hand PCA components, 10 betas) plus contact parts."""
    return make_smplx_body(load_smplx(smplx_dir, gender, num_betas=N_BETAS, num_pca_comps=12), segments)


def split_pose(x):
    """(..., 79) -> dict transl (..., 3), global_orient (..., 3), betas (..., 10), body_pose (..., 63)."""
    if x.shape[-1] != SMPLX_POSE_DIM:
        raise ValueError(f"SMPL-X pose: expected (..., {SMPLX_POSE_DIM}) = [transl 3, global_orient 3, betas 10, "
                         f"body_pose 63], got {x.shape}")
    return dict(transl=x[..., 0:3], global_orient=x[..., 3:6], betas=x[..., 6:16], body_pose=x[..., 16:79])


def pose_vector(transl, global_orient, betas, body_pose) -> np.ndarray:
    """Inverse of :func:`split_pose` (NumPy): (..., 79) float32."""
    return np.concatenate([np.asarray(a, np.float64) for a in (transl, global_orient, betas, body_pose)],
                          -1).astype(np.float32)


def smplx_vertex_normals(vertices: jax.Array, faces: jax.Array) -> jax.Array:
    """(V, 3) unit vertex normals: per face cross(unit e01, unit e02), summed per vertex, normalised."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    unit = lambda e: e / jnp.maximum(jnp.linalg.norm(e, axis=-1, keepdims=True), 1e-12)  # noqa: E731
    fn = jnp.cross(unit(b - a), unit(c - a))
    n = jnp.zeros_like(vertices).at[faces.reshape(-1)].add(jnp.repeat(fn, 3, axis=0))
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def smplx_body_vertices(body: SMPLXBody, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Posed surface of one pose x (79,): vertices (V, 3) m and unit outward normals (V, 3)."""
    p = split_pose(x.astype(body.model.v_template.dtype))
    v = smplx_forward(body.model, transl=p["transl"], global_orient=p["global_orient"], betas=p["betas"],
                      body_pose=p["body_pose"]).vertices
    return v, smplx_vertex_normals(v, body.faces)


def pelvis_offset(body: SMPLXBody, betas: np.ndarray) -> np.ndarray:
    """Rest pelvis o(betas) (..., 3), m, of shapes betas (..., 10) (NumPy; the posed pelvis is transl + o)."""
    b = np.asarray(betas, np.float64)
    return np.asarray(body.pelvis0, np.float64) + b @ np.asarray(body.pelvis_betas, np.float64).T


def transform_smplx_poses(body: SMPLXBody, x: np.ndarray, R: np.ndarray, t=None) -> np.ndarray:
    """Move posed bodies x (..., 79) rigidly by rotations R (..., 3, 3) (or one (3, 3)) and translations t (..., 3).

    Returns (..., 79) float64 whose vertices are R v + t of the input's (betas and body_pose unchanged).
    """
    from scipy.spatial.transform import Rotation

    x = np.asarray(x, np.float64)
    split_pose(x)
    lead = x.shape[:-1]
    R = np.broadcast_to(np.asarray(R, np.float64), lead + (3, 3))
    t = np.zeros(lead + (3,)) if t is None else np.broadcast_to(np.asarray(t, np.float64), lead + (3,))
    o = pelvis_offset(body, x[..., 6:16])
    out = x.copy()
    out[..., 0:3] = np.einsum("...ab,...b->...a", R, x[..., 0:3] + o) - o + t
    Ro = Rotation.from_matrix(R.reshape(-1, 3, 3)) * Rotation.from_rotvec(x[..., 3:6].reshape(-1, 3))
    out[..., 3:6] = Ro.as_rotvec().reshape(lead + (3,))
    return out


def rotate_smplx_poses_z(body: SMPLXBody, x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotate posed bodies x (B, ..., 79) about the world z axis through the origin by theta (B,) rad."""
    x = np.asarray(x, np.float64)
    th = np.asarray(theta, np.float64).reshape((-1,) + (1,) * (x.ndim - 2))
    th = np.broadcast_to(th, x.shape[:-1])
    c, s, z, one = np.cos(th), np.sin(th), np.zeros_like(th), np.ones_like(th)
    R = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, one], -1)], -2)
    return transform_smplx_poses(body, x, R)
