"""A capsule-convex contact that MJX's own routine misses, restored (opt-in).

MJX's ``collision_convex._capsule_convex`` picks the face of least penetration, clips the capsule segment to that
one face and otherwise looks for a *shallow* edge contact. On finely tessellated hulls (the 64-vertex pieces of
``sdjax.sim._padding``) the clipped segment often falls beside the chosen triangle, so a capsule a few millimetres
inside the object gets no contact at all (``evals/mjx_contact_coverage.py`` counts them against C MuJoCo).

``capsule_convex_fallback`` runs MJX's routine and, only where it returns no contact, tests whether the capsule
(segment ``[a, b]``, radius ``r``) really overlaps the polytope: the segment meets the polytope (Cyrus-Beck clipping
against every face plane), or an endpoint lies within ``r`` of a face whose interior it projects into, or the segment
comes within ``r`` of a hull edge. Those cases are complete for a segment against a convex polytope with triangular
or polygonal faces. Where it overlaps, one contact is added on the face of least penetration (the separating-axis
depth over the face normals), at the capsule's deepest point along that face normal.

The grasp backends use it when ``GraspProtocol.mjx_capsule_fallback`` is set (``sdjax.sim._mjx_backend.
contact_routines`` wraps their compilation); the presets leave it off.

Shapes: ``cap`` is MJX's ``GeomInfo`` (pos (3,), mat (3, 3), size (3,) = [radius, half-length, -]); ``convex`` is
``ConvexInfo`` (pos, mat, face (F, V, 3) face vertices, face_normal (F, 3), vert, edge (E, 2), ...), all in metres.
Returns MJX's (dist (2,), pos (2, 3), normal (2, 3)) in the world frame.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
from mujoco.mjx._src import collision_convex as _cc

_ORIGINAL = _cc._capsule_convex


def plane_distances(ends, faces, normals):
    """(F, 2) signed distances of the points ``ends`` (2, 3) from the planes of ``faces`` (F, V, 3) with outward
    ``normals`` (F, 3)."""
    return jnp.einsum("efk,fk->fe", ends[:, None] - faces[None, :, 0], normals)


def _overlaps(a, b, r, d, faces, normals, edges):
    """Whether segment [a, b] (convex frame) dilated by ``r`` overlaps the polytope (faces (F, V, 3), outward
    normals (F, 3), edges (E, 2, 3)); ``d`` (F, 2) = ``plane_distances([a, b], faces, normals)``."""
    d0, d1 = d[:, 0], d[:, 1]
    # Cyrus-Beck: the parameter interval of the segment inside every half-space dot(x - f0, n) <= 0
    denom = jnp.where(jnp.abs(d0 - d1) < 1e-12, 1e-12, d0 - d1)
    t = d0 / denom
    enter = jnp.max(jnp.where((d0 > 0) & (d1 <= 0), t, 0.0))
    leave = jnp.min(jnp.where((d1 > 0) & (d0 <= 0), t, 1.0))
    outside = jnp.any((d0 > 0) & (d1 > 0))
    meets = ~outside & (enter <= leave)

    def in_face(p, face, n):  # p projects into the (convex) face polygon: inside every side plane
        side = jnp.cross(jnp.roll(face, -1, axis=0) - face, n)
        return jnp.all(jnp.einsum("vk,vk->v", p[None] - face, side) <= 1e-9)

    def endpoint_near(p, d):
        inside = jax.vmap(in_face, in_axes=(None, 0, 0))(p, faces, normals)
        return jnp.any(inside & (d >= 0) & (d < r))

    def edge_dist(e):
        pe, ps = _cc.math.closest_segment_to_segment_points(e[0], e[1], a, b)
        return jnp.linalg.norm(pe - ps)

    near_edge = jnp.min(jax.vmap(edge_dist)(edges)) < r
    return meets | endpoint_near(a, d0) | endpoint_near(b, d1) | near_edge


def capsule_convex_fallback(cap, convex):
    """MJX's capsule-convex contacts, plus one face contact where MJX finds none but the capsule overlaps."""
    dist, pos, n = _ORIGINAL(cap, convex)
    faces, normals = convex.face, convex.face_normal
    c = convex.mat.T @ (cap.pos - convex.pos)
    seg = (convex.mat.T @ cap.mat[:, 2]) * cap.size[1]
    a, b, r = c - seg, c + seg, cap.size[0]
    ends = jnp.stack([a, b])
    d = plane_distances(ends, faces, normals)
    sup = d - r  # (F, 2) plane distances of the capsule's deepest points
    smin = sup.min(axis=1)
    best = jnp.argmax(smin)
    nrm, depth = normals[best], -smin[best]
    deep = ends[jnp.argmin(sup[best])] - nrm * r
    edges = jnp.take(convex.vert, convex.edge, axis=0)
    add = jnp.all(dist >= 0) & (depth > 0) & _overlaps(a, b, r, d, faces, normals, edges)
    p_world = convex.pos + (deep + 0.5 * depth * nrm) @ convex.mat.T
    dist = jnp.where(add, dist.at[0].set(-depth), dist)
    pos = jnp.where(add, pos.at[0].set(p_world), pos)
    n = jnp.where(add, n.at[0].set(-(nrm @ convex.mat.T)), n)
    return dist, pos, n


@contextlib.contextmanager
def capsule_fallback():
    """Within the block, MJX programs traced (jit-compiled) use ``capsule_convex_fallback`` for capsule-mesh and
    capsule-box pairs. Programs compiled before or after are unaffected; the patch is process-wide while active."""
    _cc._capsule_convex = capsule_convex_fallback
    try:
        yield
    finally:
        _cc._capsule_convex = _ORIGINAL
