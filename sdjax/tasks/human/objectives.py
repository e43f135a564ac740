"""Guidance objectives for human poses and motions in scenes (SceneDiffuser eqs. A6-A8), per sample.

Each objective is written for ONE body (or one motion) and returns a scalar, so a batch gradient is
``jax.vmap(jax.grad(phi))`` and one sample's gradient never depends on the others. The original pools the SDF
penetration over the whole batch; :func:`collision_loss_batch` keeps that behaviour behind
``pool_over_batch=True`` for comparisons.

- Collision (A6): mean |sdf| over the body vertices with negative scene SDF (0 if none).
- Contact (A7): over contact-part vertices whose outward normal points down within ``degree_threshold`` degrees
  (normals detached), the mean nearest distance to the scene points. sdjax uses TRUE distances; the original used
  squared chamfer distances (``squared_distance=True`` reproduces it).
- Smoothness (A8): mean over (frames, vertices, xyz) of the squared second difference of vertex positions.
- Scene-point penetration (an sdjax addition, not in the paper): A6 seen from the other side. Over the scene points
  nearest the body, the mean depth of those the paper's non-collision test puts inside the body (the nearest body
  vertex's normal faces away from the point). A6 looks only at body vertices in the SDF, so it misses furniture
  edges poking between vertices, the SDF grid's interpolation error at box edges, and the concave gaps between
  limbs where the paper's nearest-vertex test calls a touching scene point "inside"; this term sees what the
  paper's score counts. ``HumanGuidanceWeights.scene_points`` = 0 gives the paper's guidance.

Weights: alpha = 1.0 (collision), 0.02 (contact), 0.001 (smoothness), as in the paper and the original scripts.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.data.scene_sdf import SceneSDF, scene_sdf_query

__all__ = ["HumanGuidanceWeights", "collision_loss", "collision_loss_batch", "contact_loss", "nearest_distance",
           "nearest_vertex_signed_distance", "nearest_scene_points", "scene_penetration_loss", "smoothness_loss",
           "pose_objective", "motion_objective"]


@dataclasses.dataclass(frozen=True)
class HumanGuidanceWeights:
    """alpha_1..3 of eqs. A6-A8 and the contact settings (the original's defaults).

    ``scene_points`` weights :func:`scene_penetration_loss` (an sdjax addition; 0, the paper's guidance, by
    default here) over the ``near_points`` scene points nearest the body. ``contact_near`` > 0 (an sdjax option)
    takes A7 over the ``contact_near`` room points nearest the body instead of the fixed guide subset: the same
    nearest distances as the full room cloud near the body, at the cost of the subset (0: the guide points).
    ``contact_margin`` > 0 (an sdjax option) gives A7 a dead zone: a vertex within the margin of the scene adds
    nothing and pulls no further, so A7 brings the contact parts within reach instead of pressing them into the
    surface against A6 (0: the paper's A7).
    """

    collision: float = 1.0
    contact: float = 0.02
    smoothness: float = 0.001
    degree_threshold: float = 15.0
    squared_distance: bool = False
    scene_points: float = 0.0
    near_points: int = 2048
    contact_near: int = 0
    contact_margin: float = 0.0


def nearest_scene_points(vertices: jax.Array, scene_points: jax.Array, k: int) -> jax.Array:
    """The k scene points (N, 3) nearest the centroid of a body's vertices (V, 3) -> (min(k, N), 3), chosen
    without gradient (a local window of the room cloud, so per-vertex searches cost k instead of N)."""
    c = jax.lax.stop_gradient(jnp.mean(vertices, 0))
    k = min(int(k), scene_points.shape[0])
    _, idx = jax.lax.top_k(-jnp.sum((jax.lax.stop_gradient(scene_points) - c) ** 2, -1), k)
    return scene_points[idx]


def collision_loss(vertices: jax.Array, sdf: SceneSDF) -> jax.Array:
    """A6 for one body: vertices (V, 3) m -> () mean |sdf| of the penetrating vertices, metres (0 if none)."""
    d = scene_sdf_query(sdf, vertices)
    neg = (d < 0).astype(d.dtype)
    return jnp.sum(jnp.abs(d) * neg) / jnp.maximum(jnp.sum(neg), 1.0)


def collision_loss_batch(vertices: jax.Array, sdf: SceneSDF, *, pool_over_batch: bool = False) -> jax.Array:
    """A6 for a batch: vertices (B, V, 3) -> (B,) per-sample losses.

    With ``pool_over_batch=True`` (the original's bug) every entry is the batch-pooled value
    sum_b sum_v |sdf|[neg] / count_neg over the batch, so its gradient couples samples.
    """
    if not pool_over_batch:
        return jax.vmap(collision_loss, in_axes=(0, None))(vertices, sdf)
    d = scene_sdf_query(sdf, vertices)
    neg = (d < 0).astype(d.dtype)
    pooled = jnp.sum(jnp.abs(d) * neg) / jnp.maximum(jnp.sum(neg), 1.0)
    return jnp.full(vertices.shape[:1], pooled)


def nearest_distance(queries: jax.Array, points: jax.Array, *, squared: bool = False) -> jax.Array:
    """Distance from each query (Q, 3) to its nearest point in points (N, 3) -> (Q,), metres (or m^2 if squared).

    The true distance uses a gradient-safe square root (no NaN at zero distance). The nearest point is found without
    gradient and the distance recomputed to it, which has the value and gradient of the min (up to ties) but keeps no
    (Q, N) residuals for the backward pass (the motion guidance takes it over B x frames bodies).
    """
    q0, p0 = jax.lax.stop_gradient(queries), jax.lax.stop_gradient(points)
    idx = jnp.argmin(jnp.sum((q0[:, None, :] - p0[None, :, :]) ** 2, -1), axis=1)
    d2 = jnp.sum((queries - points[idx]) ** 2, -1)
    if squared:
        return d2
    return jnp.sqrt(jnp.maximum(d2, 1e-12))


def nearest_vertex_signed_distance(points: jax.Array, vertices: jax.Array, normals: jax.Array) -> jax.Array:
    """Signed distance of each point (N, 3) to a body surface (V, 3) with outward normals (V, 3) -> (N,), metres.

    The paper's test: the nearest vertex v gives sign((v - p) . n_v) |v - p| (positive inside). The nearest vertex
    and the sign are chosen without gradient; the gradient flows through |v - p| (safe at zero distance).
    """
    c = jax.lax.stop_gradient(jnp.mean(vertices, 0))
    p0, v0 = jax.lax.stop_gradient(points) - c, jax.lax.stop_gradient(vertices) - c
    # |v|^2 - 2 p.v ranks the vertices like |p - v|^2 with an (N, V) matrix product, no (N, V, 3) temporary
    # (centred on the body, so float32 resolves sub-millimetre differences)
    j = jnp.argmin(jnp.sum(v0 ** 2, -1)[None, :] - 2.0 * p0 @ v0.T, axis=1)
    diff = vertices[j] - points
    sign = jnp.sign(jnp.sum(jax.lax.stop_gradient(diff) * jax.lax.stop_gradient(normals)[j], -1))
    return sign * jnp.sqrt(jnp.maximum(jnp.sum(diff ** 2, -1), 1e-12))


def scene_penetration_loss(vertices: jax.Array, normals: jax.Array, scene_points: jax.Array, *,
                           near_points: int = 2048) -> jax.Array:
    """Scene points inside one body: mean depth (m) of the penetrating ones among the ``near_points`` scene points
    (N, 3) nearest the body's centroid (0 if none). vertices / normals: (V, 3) posed surface, outward normals."""
    s = nearest_vertex_signed_distance(nearest_scene_points(vertices, scene_points, near_points), vertices, normals)
    inside = (s > 0).astype(s.dtype)
    return jnp.sum(s * inside) / jnp.maximum(jnp.sum(inside), 1.0)


def contact_loss(vertices: jax.Array, normals: jax.Array, scene_points: jax.Array, *,
                 degree_threshold: float = 15.0, squared_distance: bool = False, margin: float = 0.0) -> jax.Array:
    """A7 for one body's contact-part vertices.

    Args:
      vertices: (C, 3) contact-part vertices, m. normals: (C, 3) their outward normals (detached here).
      scene_points: (N, 3) scene surface samples, m.
      degree_threshold: keep vertices whose normal is within this many degrees of straight down (-z).
      squared_distance: use squared nearest distances (the original) instead of true distances.
      margin: dead zone, m (an sdjax option; 0 = the paper's): each distance becomes max(dist - margin, 0).
    Returns:
      () sum(dist * mask) / (sum(mask) + 1e-6).
    """
    n = jax.lax.stop_gradient(normals)
    n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    mask = (-n[:, 2] > np.cos(np.deg2rad(degree_threshold))).astype(vertices.dtype)
    dist = nearest_distance(vertices, scene_points, squared=squared_distance)
    if margin:
        dist = jnp.maximum(dist - margin, 0.0)
    return jnp.sum(dist * mask) / (jnp.sum(mask) + 1e-6)


def smoothness_loss(vertices: jax.Array) -> jax.Array:
    """A8 for one motion: vertices (T, V, 3) -> () mean squared second difference, m^2."""
    if vertices.ndim != 3 or vertices.shape[0] < 3:
        raise ValueError(f"smoothness_loss: expected (T >= 3, V, 3), got {vertices.shape}")
    acc = vertices[2:] - 2.0 * vertices[1:-1] + vertices[:-2]
    return jnp.mean(acc ** 2)


def pose_objective(vertices: jax.Array, normals: jax.Array, contact_idx: jax.Array, sdf: SceneSDF,
                   scene_points: jax.Array, weights: HumanGuidanceWeights = HumanGuidanceWeights(),
                   room_points: jax.Array | None = None) -> jax.Array:
    """alpha_1 * A6 + alpha_2 * A7 (+ ``weights.scene_points`` x the scene-point penetration) for one posed body
    (lower is better).

    Args:
      vertices / normals: (V, 3) posed surface. contact_idx: (C,) int indices of the contact-part vertices.
      sdf: scene SDF. scene_points: (N, 3), for A7 and, unless ``room_points`` (N', 3) is given, the scene-point
      term (which looks at the ``weights.near_points`` of them nearest the body). With ``weights.contact_near``
      A7 looks at that many points of ``room_points`` (default ``scene_points``) nearest the body.
    """
    pts = scene_points if room_points is None else room_points
    coll = collision_loss(vertices, sdf)
    a7_pts = nearest_scene_points(vertices, pts, weights.contact_near) if weights.contact_near else scene_points
    cont = contact_loss(vertices[contact_idx], normals[contact_idx], a7_pts,
                        degree_threshold=weights.degree_threshold, squared_distance=weights.squared_distance,
                        margin=weights.contact_margin)
    out = weights.collision * coll + weights.contact * cont
    if weights.scene_points:
        out = out + weights.scene_points * scene_penetration_loss(vertices, normals, pts,
                                                                  near_points=weights.near_points)
    return out


def motion_objective(vertices: jax.Array, normals: jax.Array, contact_idx: jax.Array, sdf: SceneSDF,
                     scene_points: jax.Array, weights: HumanGuidanceWeights = HumanGuidanceWeights()) -> jax.Array:
    """A6 + A7 averaged over frames 1.. (frame 0 is the given start, as in the original) + alpha_3 * A8.

    vertices / normals: (T, V, 3).
    """
    per = jax.vmap(pose_objective, in_axes=(0, 0, None, None, None, None))(
        vertices[1:], normals[1:], contact_idx, sdf, scene_points, weights)
    return jnp.mean(per) + weights.smoothness * smoothness_loss(vertices)
