"""Signed distance grids for objects: host-side construction (NumPy/SciPy) and a pure-JAX trilinear query.

Grid layout. ``values[i, j, k]`` is the signed distance (metres, negative inside) at the point
``origin + spacing * (i, j, k)``. The grid is a cube of ``n`` points per axis with one spacing, centred on the
mesh's bounding box and padded by ``pad`` metres on every side of the longest extent. With the defaults
(``n = 64``, ``pad = 0.02``) a 10 cm object gets a 2.2 mm spacing and a 33 cm hammer a 5.9 mm spacing.

Construction (``build_sdf_grid``), for a closed, consistently oriented triangle mesh:

1. Unsigned distance (``mesh_distance``): each grid point gets the exact point-triangle distance to candidate
   faces, those of its 8 nearest surface samples (SciPy kd-trees: a coarse set of 8192 samples for all points, a
   dense set of one sample per (0.5 mm)^2 plus every face centroid for points within 3 cells of the surface). It
   is exact whenever the true closest face is a candidate, which is the case near the surface.
2. Sign: grid points farther than half a cell diagonal from the surface take their sign from a flood fill of the
   outside (6-connected, from the grid border, which the padding keeps outside); points within that band take it
   from the closest face's outward normal, ``sign((p - c) . n)``, choosing among equally close faces the one whose
   normal is best aligned with ``p - c`` (this is exact for points whose closest feature is a face interior or an
   edge).

Query (``sdf_query``): trilinear interpolation inside the grid; outside it the distance at the clamped point plus
the distance to the grid box, so hand points far from the object still get a correct-direction gradient. It is
pure JAX, usable under ``jit``, ``vmap`` and ``grad`` (the returned gradient is the exact gradient of the
interpolant).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = ["SDFGrid", "build_sdf_grid", "convex_union_sdf_grid", "sdf_query", "sdf_value", "stack_sdf_grids",
           "closest_points_on_triangles"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, eq=False)
class SDFGrid:
    """A cubic signed-distance grid (a pytree: every field is a leaf, so grids of equal ``n`` stack and vmap).

    Attributes:
      origin: (3,) position of ``values[0, 0, 0]`` in the object frame, metres.
      spacing: () grid spacing, metres.
      values: (n, n, n) float32 signed distance, metres, negative inside; or (N, n, n, n), a stack of grids of which
        ``layer`` is used.
      layer: None, or () int: the grid of a stacked ``values`` that this grid reads. A vmap over objects that
        batches ``layer`` and leaves the stack unbatched gathers only the 8 corner values of each query instead of
        copying a whole grid per row.
    """

    origin: np.ndarray | jax.Array
    spacing: np.ndarray | jax.Array
    values: np.ndarray | jax.Array
    layer: jax.Array | None = None


def stack_sdf_grids(grids: list[SDFGrid]) -> SDFGrid:
    """Stack grids of equal resolution into one batched SDFGrid (leading axis = object index)."""
    shapes = {g.values.shape for g in grids}
    if len(shapes) != 1:
        raise ValueError(f"stack_sdf_grids: all grids must have the same resolution, got {sorted(shapes)}")
    return SDFGrid(
        origin=np.stack([np.asarray(g.origin) for g in grids]),
        spacing=np.stack([np.asarray(g.spacing) for g in grids]),
        values=np.stack([np.asarray(g.values) for g in grids]),
    )


# ----------------------------------------------------------------------------------------------------------------
# Host-side construction
# ----------------------------------------------------------------------------------------------------------------


def closest_points_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point on triangle (a, b, c) to p, vectorised over the leading axes (all inputs (..., 3)).

    Region tests on barycentric coordinates (vertex, edge and face regions); returns (..., 3).
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("...i,...i->...", ab, ap)
    d2 = np.einsum("...i,...i->...", ac, ap)
    bp = p - b
    d3 = np.einsum("...i,...i->...", ab, bp)
    d4 = np.einsum("...i,...i->...", ac, bp)
    cp = p - c
    d5 = np.einsum("...i,...i->...", ab, cp)
    d6 = np.einsum("...i,...i->...", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    tiny = 1e-30
    # Face interior by default.
    denom = va + vb + vc
    denom = np.where(np.abs(denom) < tiny, tiny, denom)
    v = vb / denom
    w = vc / denom
    out = a + ab * v[..., None] + ac * w[..., None]
    # Edge BC.
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    t = (d4 - d3) / np.maximum((d4 - d3) + (d5 - d6), tiny)
    out = np.where(e_bc[..., None], b + (c - b) * t[..., None], out)
    # Edge AC.
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t = d2 / np.maximum(d2 - d6, tiny)
    out = np.where(e_ac[..., None], a + ac * t[..., None], out)
    # Edge AB.
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t = d1 / np.maximum(d1 - d3, tiny)
    out = np.where(e_ab[..., None], a + ab * t[..., None], out)
    # Vertex regions.
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out


def _surface_samples(vertices, faces, n, rng):
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    fid = rng.choice(len(faces), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1, r2 = np.where(flip, 1 - r1, r1), np.where(flip, 1 - r2, r2)
    t = tri[fid]
    pts = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    # Always include the face centroids so that every face is a candidate for some grid point.
    return np.concatenate([pts, tri.mean(1)]), np.concatenate([fid, np.arange(len(faces))])


def _exact_candidates(p, cf, tri, fn):
    """Exact distance from p (c, 3) to candidate faces cf (c, k); returns (dist (c,), sign (c,))."""
    t = tri[cf]  # (c, k, 3, 3)
    pp = np.broadcast_to(p[:, None, :], cf.shape + (3,))
    cp = closest_points_on_triangles(pp, t[..., 0, :], t[..., 1, :], t[..., 2, :])
    diff = pp - cp
    d = np.linalg.norm(diff, axis=-1)  # (c, k)
    dmin = d.min(axis=1, keepdims=True)
    # Among (numerically) equally close faces, take the one whose normal is best aligned with p - c.
    cosang = np.einsum("ckj,ckj->ck", diff, fn[cf]) / np.maximum(d, 1e-30)
    tie = d <= dmin * (1 + 1e-6) + 1e-12
    best = np.argmax(np.where(tie, np.abs(cosang), -1.0), axis=1)
    return dmin[:, 0], np.where(cosang[np.arange(len(p)), best] >= 0, 1.0, -1.0)


def mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, *, k: int = 8, seed: int = 0,
                  band: float = 0.01, n_coarse: int = 8192, chunk: int = 32768) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points to a triangle mesh and the sign given by the closest face's normal (host, NumPy).

    Every point gets the exact point-triangle distance to a set of candidate faces: the faces of its ``k`` nearest
    samples in a coarse set of ``n_coarse`` surface samples, plus, for points within ``band`` of the coarse set
    (plus its spacing), the faces of its ``k`` nearest samples in a dense set (one per (0.5 mm)^2, 20k-200k, plus
    every face centroid). (Two sets because kd-tree queries far from a surface in a dense set are slow.)

    Args:
      points: (P, 3) query points, metres. vertices: (V, 3). faces: (F, 3) int, outward (counter-clockwise) winding.
      k: nearest samples whose faces are tested exactly. band: metres. seed: seed of the samples.
    Returns:
      dist: (P,) distance to the closest candidate face, metres.
      sign: (P,) +1 where the closest face's outward normal points toward the point, -1 otherwise.
    """
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    points = np.asarray(points, np.float64)
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(fn, axis=1)
    fn /= np.maximum(2 * area[:, None], 1e-30)
    n_dense = int(np.clip(area.sum() / (0.5e-3) ** 2, 20_000, 200_000))
    rng = np.random.default_rng(seed)
    dense, dense_face = _surface_samples(vertices, faces, n_dense, rng)
    coarse, coarse_face = dense[:n_coarse], dense_face[:n_coarse]
    coarse_gap = 2.0 * np.sqrt(area.sum() / n_coarse)
    coarse_tree, dense_tree = cKDTree(coarse), cKDTree(dense)
    dist = np.empty(len(points))
    sign = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk]
        dc, ic = coarse_tree.query(p, k=k)
        dist[s:s + chunk], sign[s:s + chunk] = _exact_candidates(p, coarse_face[ic], tri, fn)
        near = np.flatnonzero(dc[:, 0] <= band + coarse_gap)
        if len(near):
            _, idx = dense_tree.query(p[near], k=k)
            d_near, s_near = _exact_candidates(p[near], dense_face[idx], tri, fn)
            better = d_near < dist[s + near]
            dist[s + near[better]] = d_near[better]
            sign[s + near[better]] = s_near[better]
    return dist, sign


def _grid_nodes(origin: np.ndarray, spacing: float, n: int) -> np.ndarray:
    """(n^3, 3) node positions ``origin + spacing * (i, j, k)``, in ``values[i, j, k]`` order (C order)."""
    ax = np.arange(n) * spacing
    return origin + np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)


def build_sdf_grid(vertices: np.ndarray, faces: np.ndarray, *, n: int = 64, pad: float = 0.02,
                   seed: int = 0) -> SDFGrid:
    """Signed distance grid of a closed, outward-oriented triangle mesh (see the module docstring).

    Args:
      vertices: (V, 3) float, metres. faces: (F, 3) int.
      n: grid points per axis (>= 4). pad: margin around the longest bounding-box extent, metres.
      seed: seed of the surface samples used to find candidate faces.
    Returns:
      SDFGrid with NumPy leaves (origin float64 (3,), spacing float64 (), values float32 (n, n, n)).
    Raises:
      ValueError: on bad shapes or parameters.
    """
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise ValueError(f"vertices: expected (V>=4, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 4:
        raise ValueError(f"faces: expected (F>=4, 3) int, got {faces.shape}")
    if n < 4 or pad <= 0:
        raise ValueError(f"build_sdf_grid: need n >= 4 and pad > 0, got n={n}, pad={pad}")
    lo, hi = vertices.min(0), vertices.max(0)
    length = float((hi - lo).max()) + 2 * pad
    spacing = length / (n - 1)
    origin = 0.5 * (lo + hi) - 0.5 * length
    grid = _grid_nodes(origin, spacing, n)
    dist, sign_face = mesh_distance(grid, vertices, faces, seed=seed, band=3.0 * spacing)
    dist = dist.reshape(n, n, n)
    sign_face = sign_face.reshape(n, n, n)
    near = dist <= 0.5 * np.sqrt(3.0) * spacing * 1.01  # every cell the surface passes through
    labels, _ = ndimage.label(~near)  # 6-connected components of the far cells
    border = np.unique(np.concatenate([labels[[0, -1]].ravel(), labels[:, [0, -1]].ravel(),
                                       labels[:, :, [0, -1]].ravel()]))
    outside = np.isin(labels, border[border > 0])
    sign = np.where(near, sign_face, np.where(outside, 1.0, -1.0))
    values = (sign * dist).astype(np.float32)
    return SDFGrid(origin=origin, spacing=np.asarray(spacing, np.float64), values=values)


def convex_union_sdf_grid(hulls, like: SDFGrid, *, band: float = 0.01, seed: int = 0) -> SDFGrid:
    """Signed distance grid of the union of convex pieces (an object's collision decomposition), on ``like``'s grid.

    This is the geometry the physics test collides with; it fills the mesh's concavities (a can's recessed lid, a
    ball's seams), so hand points the mesh grid puts outside can lie inside a piece. Per piece, a node inside all of
    its face planes gets ``max_f (n_f . p + b_f)`` (exact for a convex body); a node outside but within ``band`` of
    the piece's planes gets its distance to the piece's triangles (``mesh_distance``, exact near the surface). The
    union is the minimum over pieces (exact outside, a lower bound on the depth inside overlapping pieces). Nodes
    farther than ``band`` from every piece (where only the direction to the object matters) keep ``like``'s value,
    raised to the pieces' plane bound where that is larger, so the field stays continuous and positive there.

    Args:
      hulls: sequence of (vertices (V, 3), faces (F, 3)) convex pieces, metres (faces may be unoriented).
      like: the grid whose origin, spacing, size and far field the result takes (the mesh's own SDF grid).
      band: metres beyond a piece's planes within which distances are exact.
      seed: seed of ``mesh_distance``'s surface samples.
    Returns:
      SDFGrid with NumPy leaves, same layout as ``like``.
    Raises:
      ValueError: no pieces, or a piece with fewer than 4 vertices.
    """
    from scipy.spatial import ConvexHull

    hulls = list(hulls)
    if not hulls:
        raise ValueError("convex_union_sdf_grid: need at least one convex piece")
    n = int(np.asarray(like.values).shape[0])
    spacing = float(np.asarray(like.spacing))
    origin = np.asarray(like.origin, np.float64)
    grid = _grid_nodes(origin, spacing, n)
    out = np.full(len(grid), np.inf)  # exact union distance where some piece is within the band
    bound = np.full(len(grid), np.inf)  # min over pieces of the plane bound (<= the distance to the union)
    for v, _ in hulls:
        v = np.asarray(v, np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise ValueError(f"convex_union_sdf_grid: a piece needs (V>=4, 3) vertices, got {v.shape}")
        ch = ConvexHull(v)
        plane = (grid @ ch.equations[:, :3].T + ch.equations[:, 3]).max(1)  # <= 0 inside; unit normals
        bound = np.minimum(bound, plane)
        d = np.where(plane <= 0, plane, np.inf)
        near = np.flatnonzero((plane > 0) & (plane <= band))
        if len(near):
            dist, _ = mesh_distance(grid[near], v, ch.simplices, seed=seed, band=3.0 * spacing)
            d[near] = np.maximum(dist, plane[near])
        out = np.minimum(out, d)
    far = ~np.isfinite(out)
    out[far] = np.maximum(bound[far], np.asarray(like.values, np.float64).reshape(-1)[far])
    return SDFGrid(origin=origin, spacing=np.asarray(spacing, np.float64),
                   values=out.reshape(n, n, n).astype(np.float32))


# ----------------------------------------------------------------------------------------------------------------
# Pure-JAX query
# ----------------------------------------------------------------------------------------------------------------


class _Layer:
    """``values[layer]`` of a stacked grid, indexed without materialising the layer (one gather per lookup)."""

    def __init__(self, values, layer):
        self.values, self.layer, self.shape = values, layer, values.shape[1:]

    def astype(self, dtype):
        return _Layer(self.values.astype(dtype), self.layer)

    def __getitem__(self, ijk):
        return self.values[(self.layer, *ijk)]


def sdf_value(grid: SDFGrid, p: jax.Array) -> jax.Array:
    """Signed distance at one point p (3,) in the object frame, metres (differentiable, see ``sdf_query``)."""
    values = jnp.asarray(grid.values)
    if grid.layer is not None:
        if values.ndim != 4:
            raise ValueError(f"SDFGrid.layer needs stacked (N, n, n, n) values, got shape {values.shape}")
        values = _Layer(values, grid.layer)
    n = values.shape[-1]
    spacing = jnp.asarray(grid.spacing, dtype=p.dtype)
    x = (p - jnp.asarray(grid.origin, dtype=p.dtype)) / spacing
    xc = jnp.clip(x, 0.0, n - 1.0)
    i0 = jnp.clip(jnp.floor(xc), 0, n - 2).astype(jnp.int32)
    t = xc - i0
    vals = values.astype(p.dtype)
    acc = 0.0
    for dx in (0, 1):
        wx = t[0] if dx else 1.0 - t[0]
        for dy in (0, 1):
            wy = t[1] if dy else 1.0 - t[1]
            for dz in (0, 1):
                wz = t[2] if dz else 1.0 - t[2]
                acc = acc + wx * wy * wz * vals[i0[0] + dx, i0[1] + dy, i0[2] + dz]
    # Distance from p to the grid box (0 inside it), gradient-safe at 0.
    out2 = jnp.sum((x - xc) ** 2)
    safe = jnp.sqrt(jnp.where(out2 > 0, out2, 1.0))
    outside = jnp.where(out2 > 0, safe, 0.0) * spacing
    return acc + outside


def sdf_query(grid: SDFGrid, p: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Signed distance and its gradient at one point.

    Args:
      grid: SDFGrid (NumPy or JAX leaves; unbatched).
      p: (3,) point in the object frame, metres.
    Returns:
      d: () signed distance, metres (negative inside).
      grad: (3,) gradient of d w.r.t. p (about unit length near the surface; outward).
    Use ``jax.vmap(sdf_query, in_axes=(None, 0))`` for many points; differentiable under ``jax.grad``.
    """
    return jax.value_and_grad(sdf_value, argnums=1)(grid, p)
