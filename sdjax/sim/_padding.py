"""Fixed-shape collision geometry, so that one compiled MJX program serves every object.

MJX traces a program per model *structure*: the number of object pieces (geoms, contact pairs) and, per convex
mesh, the array shapes of its hull (vertices, faces, edges). Objects made by ``sdjax.data.sim_object`` differ in
both, so by default every object costs its own compilation (about 50 s on a GPU, 30-70 s on a CPU). A
``HullPadding`` gives every object the same structure:

* **Pieces.** Every object gets exactly ``n_pieces`` pieces: its own, then *dummy* pieces (a small polytope
  ``DUMMY_OFFSET`` m away from the object along +z in the object frame, so no hand point can reach it; its contacts
  are computed but never active).
* **Vertices.** Every piece gets exactly ``n_verts`` vertices in strictly convex position, so its hull is a
  triangulated polytope with ``2 n_verts - 4`` faces and ``3 n_verts - 6`` edges. The vertices are support points of
  the piece's hull Minkowski-grown by ``eps``: ``x(u) = argmax_{v in hull} u . v + eps u`` for one direction ``u``
  inside the normal cone of each own hull vertex (its vertex normal) plus Fibonacci-sphere directions for the rest.
  Each ``x(u)`` is the unique maximiser of ``u . x`` over the grown hull, so every point is a hull vertex. The
  padded piece contains the original one and lies within ``eps`` (0.5 mm by default) of it.
* **Hull arrays.** MJX's own hull preprocessing merges near-coplanar triangles into polygons, which would make the
  face arrays differ again; the MJX backend therefore gives every padded piece its triangulated hull
  (``sdjax.sim._mjx_backend``), ``2 n_verts - 4`` triangles and ``3 n_verts - 6`` edges for every object.

Construction is deterministic in ``seed``; a piece whose hull comes out with the wrong counts (near-degenerate
directions) is rebuilt with the next rotation of the direction set and a larger ``eps``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

DUMMY_OFFSET = 20.0
"""m, distance of dummy pieces from the object origin (along +z, object frame)."""

DUMMY_RADIUS = 0.005
"""m, radius of the dummy polytope."""

MAX_TRIES = 8


@dataclasses.dataclass(frozen=True)
class HullPadding:
    """Target structure of an object's collision geometry.

    Attributes:
      n_pieces: convex pieces per object (objects with more pieces raise).
      n_verts: vertices per piece (>= 8; pieces with more hull vertices are reduced by farthest-point selection).
      eps: m, outward growth of every piece (keeps every support point a strict hull vertex).
      seed: seed of the direction sets.
    """

    n_pieces: int = 1
    n_verts: int = 64
    eps: float = 5e-4
    seed: int = 0

    def __post_init__(self):
        if int(self.n_pieces) < 1 or int(self.n_verts) < 8:
            raise ValueError(f"HullPadding: expected n_pieces >= 1 and n_verts >= 8, got {self}")
        if not self.eps > 0:
            raise ValueError(f"HullPadding.eps: expected > 0 m, got {self.eps}")


def fibonacci_directions(n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """(n, 3) near-uniform unit vectors (Fibonacci sphere), randomly rotated when ``rng`` is given."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    u = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    if rng is not None:
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        u = u @ q.T
    return u


def _hull_ok(verts: np.ndarray) -> tuple[bool, trimesh.Trimesh]:
    n = len(verts)
    hull = trimesh.convex.convex_hull(verts)
    ok = len(hull.vertices) == n and len(hull.faces) == 2 * n - 4
    return ok, hull


def pad_piece(verts: np.ndarray, n_verts: int, eps: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One convex piece -> exactly ``n_verts`` vertices in strictly convex position (see module docstring).

    Args:
      verts: (n, 3) points whose convex hull is the piece (m).
      n_verts: target vertex count.
      eps: m, outward growth.
      seed: direction-set seed.
    Returns:
      verts (n_verts, 3) float64 and faces (2 n_verts - 4, 3) int64 of the padded piece.
    Raises:
      RuntimeError: no valid polytope after ``MAX_TRIES`` rotations of the direction set.
    """
    hull = trimesh.convex.convex_hull(np.asarray(verts, np.float64))
    own = np.asarray(hull.vertices)
    own_dir = np.asarray(hull.vertex_normals)
    if len(own) > n_verts:
        from sdjax.data.sim_object import _fps_indices

        keep = _fps_indices(own, n_verts)
        own, own_dir = own[keep], own_dir[keep]
    rng = np.random.default_rng(seed)
    e = float(eps)
    for _ in range(MAX_TRIES):
        extra = fibonacci_directions(n_verts - len(own), rng) if n_verts > len(own) else np.zeros((0, 3))
        u = np.concatenate([own_dir, extra])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        sup = own[np.argmax(u @ own.T, axis=1)]
        x = sup + e * u
        ok, h = _hull_ok(x)
        if ok:
            return np.asarray(h.vertices, np.float64), np.asarray(h.faces, np.int64)
        e *= 1.5
    raise RuntimeError(f"pad_piece: no {n_verts}-vertex strictly convex polytope after {MAX_TRIES} tries "
                       f"(piece with {len(own)} hull vertices); try another HullPadding.seed or n_verts")


def dummy_piece(n_verts: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A small ``n_verts``-vertex polytope centred ``DUMMY_OFFSET`` m above the object origin (object frame)."""
    rng = np.random.default_rng(10_000 + seed)
    for _ in range(MAX_TRIES):
        x = DUMMY_RADIUS * fibonacci_directions(n_verts, rng) + np.array([0.0, 0.0, DUMMY_OFFSET])
        ok, h = _hull_ok(x)
        if ok:
            return np.asarray(h.vertices, np.float64), np.asarray(h.faces, np.int64)
    raise RuntimeError(f"dummy_piece: no valid {n_verts}-vertex polytope")


def pad_hulls(hulls, padding: HullPadding) -> list[tuple[np.ndarray, np.ndarray]]:
    """An object's convex pieces -> exactly ``padding.n_pieces`` pieces of ``padding.n_verts`` vertices each.

    Args:
      hulls: sequence of (verts (n, 3), faces) pieces (``SimObject.hulls``).
      padding: the target structure.
    Returns:
      list of (verts (n_verts, 3), faces (2 n_verts - 4, 3)); real pieces first, then dummies.
    Raises:
      ValueError: the object has more pieces than ``padding.n_pieces``.
    """
    if len(hulls) > padding.n_pieces:
        raise ValueError(f"pad_hulls: the object has {len(hulls)} convex pieces but the padding allows "
                         f"{padding.n_pieces}; use HullPadding(n_pieces >= {len(hulls)})")
    out = [pad_piece(v, padding.n_verts, padding.eps, padding.seed + k) for k, (v, _) in enumerate(hulls)]
    out += [dummy_piece(padding.n_verts, padding.seed)] * (padding.n_pieces - len(hulls))
    return out


def pieces_bucket(n: int, buckets=(1, 2, 4, 8, 16)) -> int:
    """Smallest bucket >= n pieces (objects in one bucket share one compiled program)."""
    for b in sorted(buckets):
        if b >= n:
            return int(b)
    raise ValueError(f"pieces_bucket: {n} pieces exceed the largest bucket {max(buckets)}")
