"""Evaluation metrics for human poses in scenes (SceneDiffuser's PoseGenEval), per case over k samples.

- Diversity: APD = sum_{i != j} ||a_i - a_j|| / (k (k - 1)) and std = mean over dims of the std over samples,
  for translation, the other parameters, and body markers (taken with zero translation).
- Non-collision (the paper's): for each scene point the nearest body vertex gives a signed distance
  sign((v - p) . n_v) |v - p| (positive inside the body); the score is the fraction of scene points with
  distance <= 0. A vertex-side variant, :func:`non_collision_sdf_score`, is the fraction of body vertices with
  non-negative scene SDF (it also sees bodies buried inside furniture, which surface points cannot).
- Contact: 1 if any contact-part vertex is within ``threshold`` (0.02 m) of a scene point, by TRUE distance
  (``squared_distance=True`` compares squared distances with the threshold, as the original did: about 0.141 m).
  The paper's score also credits a body sunk into the furniture (its vertices cross the surface), so
  :func:`clean_contact_score` (an sdjax addition) counts contact only when no body vertex is deeper than the same
  threshold inside the scene SDF: touching, not penetrating.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.data.scene_sdf import SceneSDF, scene_sdf_query
from sdjax.tasks.human.objectives import nearest_distance, nearest_vertex_signed_distance

__all__ = ["apd", "std_over_samples", "diversity", "body_signed_distance", "non_collision_score",
           "non_collision_sdf_score", "contact_gap", "contact_score", "penetration_depth", "contact_scores",
           "clean_contact_score"]


def apd(a) -> float:
    """Average pairwise distance of k samples a (k, D) -> float (0 for k < 2)."""
    a = np.asarray(a, np.float64).reshape(len(a), -1)
    k = len(a)
    if k < 2:
        return 0.0
    d = np.linalg.norm(a[:, None] - a[None], axis=-1)
    return float(d.sum() / (k * (k - 1)))


def std_over_samples(a) -> float:
    """Mean over dimensions of the standard deviation over samples, a (k, ...) -> float."""
    a = np.asarray(a, np.float64).reshape(len(a), -1)
    return float(np.std(a, axis=0).mean())


def diversity(transl, params, markers) -> dict:
    """APD and std of translation (k, 3), other parameters (k, P) and markers (k, M, 3) of one case."""
    return dict(apd_transl=apd(transl), std_transl=std_over_samples(transl), apd_params=apd(params),
                std_params=std_over_samples(params), apd_markers=apd(markers), std_markers=std_over_samples(markers))


def body_signed_distance(scene_points: jax.Array, vertices: jax.Array, normals: jax.Array) -> jax.Array:
    """(N,) signed distance of each scene point to the body, metres, positive inside (nearest-vertex normal sign)."""
    return nearest_vertex_signed_distance(scene_points, vertices, normals)


def non_collision_score(scene_points: jax.Array, vertices: jax.Array, normals: jax.Array) -> jax.Array:
    """() fraction of scene points (N, 3) not inside the body (the paper's non-collision score, one sample)."""
    return jnp.mean((body_signed_distance(scene_points, vertices, normals) <= 0).astype(jnp.float32))


def non_collision_sdf_score(vertices: jax.Array, sdf: SceneSDF) -> jax.Array:
    """() fraction of body vertices (V, 3) with scene SDF >= 0 (outside the scene geometry)."""
    return jnp.mean((scene_sdf_query(sdf, vertices) >= 0).astype(jnp.float32))


def contact_gap(contact_vertices: jax.Array, scene_points: jax.Array, *, squared_distance: bool = False) -> jax.Array:
    """() nearest distance (m; m^2 if squared) from any contact-part vertex (C, 3) to the scene points (N, 3)."""
    return jnp.min(nearest_distance(contact_vertices, scene_points, squared=squared_distance))


def contact_score(contact_vertices: jax.Array, scene_points: jax.Array, *, threshold: float = 0.02,
                  squared_distance: bool = False) -> jax.Array:
    """() 1.0 if any contact-part vertex (C, 3) is within ``threshold`` m of the scene points (N, 3), else 0.0."""
    gap = contact_gap(contact_vertices, scene_points, squared_distance=squared_distance)
    return (gap < threshold).astype(jnp.float32)


def penetration_depth(vertices: jax.Array, sdf: SceneSDF) -> jax.Array:
    """() depth (m) of the deepest body vertex (V, 3) inside the scene SDF (0 if none is inside)."""
    return jnp.maximum(-jnp.min(scene_sdf_query(sdf, vertices)), 0.0)


def contact_scores(contact_vertices: jax.Array, vertices: jax.Array, scene_points: jax.Array, sdf: SceneSDF, *,
                   threshold: float = 0.02) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(gap, contact, clean contact) of one body from a single nearest-point search: :func:`contact_gap`,
    :func:`contact_score` and :func:`clean_contact_score` (true distances)."""
    gap = contact_gap(contact_vertices, scene_points)
    touching = (gap < threshold).astype(jnp.float32)
    return gap, touching, touching * (penetration_depth(vertices, sdf) <= threshold).astype(jnp.float32)


def clean_contact_score(contact_vertices: jax.Array, vertices: jax.Array, scene_points: jax.Array, sdf: SceneSDF, *,
                        threshold: float = 0.02) -> jax.Array:
    """() 1.0 if a contact-part vertex (C, 3) is within ``threshold`` m of the scene points (N, 3) AND no body vertex
    (V, 3) is deeper than ``threshold`` m inside the scene SDF, else 0.0."""
    return contact_scores(contact_vertices, vertices, scene_points, sdf, threshold=threshold)[2]
