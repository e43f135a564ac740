"""Seeded cluttered tabletop scenes for Franka motion planning: primitives, point cloud, MJCF, sphere collisions.

Layout (metres, world frame = robot base frame, z up): the Panda's base (link0) sits at the origin at table height.
The table is a box whose top is the plane z = 0, spanning x in [0.2, 1.1], y in [-0.6, 0.6] (in front of the
robot, clear of the base). Each scene holds 3..8 obstacles, each a box, a z-aligned cylinder or a sphere, resting on
the table top.

Placement heuristics (documented guarantees):
  * footprints lie in x in [0.3, 0.85], y in [-0.5, 0.5] (the arm's reachable band), at least 0.30 m from the base
    axis, so link0/link1 never touch an obstacle;
  * footprints (bounding circles) are pairwise separated by at least 0.08 m, so no obstacle walls off a region
    by merging with another ("not trivially blocking"), and heights stay <= 0.35 m so the arm can pass over;
  * boxes: half-extents 0.03-0.10 m (xy), 0.03-0.17 m (z), random yaw; cylinders: radius 0.03-0.07 m, half-height
    0.04-0.17 m; spheres: radius 0.04-0.08 m.
Placement is rejection sampling with a fixed number of tries; a scene gets fewer objects only if the tries run out
(never below 3: the generator raises).

Obstacles are stored in ``max_objects`` fixed slots (empty slots have kind -1), so batched JAX/MJX code gets static
shapes. The table is slot-independent.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

BOX, CYLINDER, SPHERE, EMPTY = 0, 1, 2, -1
TABLE_POS = np.array([0.65, 0.0, -0.025])
TABLE_HALF = np.array([0.45, 0.6, 0.025])
_REGION_X, _REGION_Y = (0.3, 0.85), (-0.5, 0.5)
_MIN_BASE_DIST = 0.30
_MIN_GAP = 0.08


@dataclasses.dataclass(frozen=True)
class TabletopScene:
    """One scene (host-side NumPy).

    Attributes:
      kind: (K,) int, BOX / CYLINDER / SPHERE or EMPTY (-1) per slot.
      pos: (K, 3) centres (m).
      size: (K, 3) box half-extents; cylinder (radius, half-height, 0); sphere (radius, 0, 0) (m).
      yaw: (K,) rotation about z (rad); only boxes use it.
      seed: the seed that generated it.
    """

    kind: np.ndarray
    pos: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    seed: int

    @property
    def n_objects(self) -> int:
        return int((self.kind != EMPTY).sum())

    def to_dict(self) -> dict:
        return {"kind": self.kind, "pos": self.pos, "size": self.size, "yaw": self.yaw, "seed": self.seed}

    @staticmethod
    def from_dict(d: dict) -> "TabletopScene":
        return TabletopScene(
            np.asarray(d["kind"]), np.asarray(d["pos"]), np.asarray(d["size"]), np.asarray(d["yaw"]), int(d["seed"])
        )


def generate_scene(seed: int, *, n_min: int = 3, n_max: int = 8, max_objects: int = 8) -> TabletopScene:
    """A random tabletop scene with n_min..n_max obstacles (see the module docstring for the heuristics)."""
    if not 1 <= n_min <= n_max <= max_objects:
        raise ValueError(f"need 1 <= n_min <= n_max <= max_objects, got {n_min}, {n_max}, {max_objects}")
    rng = np.random.default_rng(seed)
    n_target = int(rng.integers(n_min, n_max + 1))
    kind = np.full(max_objects, EMPTY, np.int32)
    pos = np.zeros((max_objects, 3))
    pos[:, 2] = -10.0  # empty slots far below the table
    size = np.zeros((max_objects, 3))
    yaw = np.zeros(max_objects)
    placed: list[tuple[float, float, float]] = []  # (x, y, footprint radius)
    n = 0
    for _ in range(400):
        if n == n_target:
            break
        k = int(rng.integers(0, 3))
        if k == BOX:
            s = np.array([rng.uniform(0.03, 0.10), rng.uniform(0.03, 0.10), rng.uniform(0.03, 0.17)])
            foot, zc = float(np.hypot(s[0], s[1])), s[2]
        elif k == CYLINDER:
            s = np.array([rng.uniform(0.03, 0.07), rng.uniform(0.04, 0.17), 0.0])
            foot, zc = s[0], s[1]
        else:
            s = np.array([rng.uniform(0.04, 0.08), 0.0, 0.0])
            foot, zc = s[0], s[0]
        x, y = rng.uniform(*_REGION_X), rng.uniform(*_REGION_Y)
        if np.hypot(x, y) - foot < _MIN_BASE_DIST:
            continue
        if any(np.hypot(x - px, y - py) < foot + pr + _MIN_GAP for px, py, pr in placed):
            continue
        placed.append((x, y, foot))
        kind[n], pos[n], size[n] = k, (x, y, zc), s
        yaw[n] = rng.uniform(-np.pi, np.pi) if k == BOX else 0.0
        n += 1
    if n < n_min:
        raise RuntimeError(f"scene seed {seed}: placed only {n} < {n_min} obstacles")
    return TabletopScene(kind, pos, size, yaw, int(seed))


# ----------------------------------------------------------------------------------------------------------------
# Primitive sets for JAX collision checks (table + obstacle slots).


def scene_arrays(scene: TabletopScene) -> dict[str, np.ndarray]:
    """Geoms of a scene as fixed-size arrays: the table first, then the K obstacle slots.

    Returns dict with kind (G,) int32, pos (G, 3), rot (G, 3, 3), size (G, 3) float32, G = K + 1. Empty slots keep
    kind -1 (ignored by :func:`sphere_clearance`).
    """
    K = len(scene.kind)
    kind = np.concatenate([[BOX], scene.kind]).astype(np.int32)
    pos = np.concatenate([TABLE_POS[None], scene.pos]).astype(np.float32)
    size = np.concatenate([TABLE_HALF[None], scene.size]).astype(np.float32)
    c, s = np.cos(scene.yaw), np.sin(scene.yaw)
    rot = np.zeros((K + 1, 3, 3), np.float32)
    rot[0] = np.eye(3)
    rot[1:, 0, 0], rot[1:, 0, 1], rot[1:, 1, 0], rot[1:, 1, 1], rot[1:, 2, 2] = c, -s, s, c, 1.0
    return {"kind": kind, "pos": pos, "rot": rot, "size": size}


def stack_scene_arrays(scenes: list[TabletopScene]) -> dict[str, np.ndarray]:
    """:func:`scene_arrays` of several scenes (same K) stacked on a leading axis."""
    arrs = [scene_arrays(s) for s in scenes]
    return {k: np.stack([a[k] for a in arrs]) for k in arrs[0]}


def _norm(v):
    """Euclidean norm with a zero (not NaN) gradient at v = 0, so the SDFs stay differentiable inside a geom."""
    sq = jnp.sum(v * v)
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def _sd_box(p, h):
    q = jnp.abs(p) - h
    return _norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q), 0.0)


def _sd_cyl(p, r, hh):
    q = jnp.stack([_norm(p[:2]) - r, jnp.abs(p[2]) - hh])
    return _norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q), 0.0)


def point_sdf(geoms: dict, x: jax.Array) -> jax.Array:
    """Signed distance (m) from one point x (3,) to each geom; (G,), +inf for empty slots. Negative inside."""

    def one(kind, pos, rot, size):
        p = rot.T @ (x - pos)
        d = jnp.stack([_sd_box(p, size), _sd_cyl(p, size[0], size[1]), _norm(p) - size[0]])
        return jnp.where(kind < 0, jnp.inf, d[jnp.clip(kind, 0, 2)])

    return jax.vmap(one)(geoms["kind"], geoms["pos"], geoms["rot"], geoms["size"])


def sphere_clearance(geoms: dict, centers: jax.Array, radii: jax.Array) -> jax.Array:
    """Clearance (m) of each sphere to the nearest scene geom: (S,); negative means penetration.

    Args:
      geoms: one scene's arrays from :func:`scene_arrays` (not batched).
      centers: (S, 3) sphere centres; radii: (S,).
    """
    d = jax.vmap(lambda c: point_sdf(geoms, c))(centers)  # (S, G)
    return jnp.min(d, axis=1) - radii


# ----------------------------------------------------------------------------------------------------------------
# Point cloud and MJCF.


def _primitive_meshes(scene: TabletopScene):
    import trimesh

    meshes = []
    top = trimesh.creation.box(extents=[2 * TABLE_HALF[0], 2 * TABLE_HALF[1], 2 * TABLE_HALF[2]])
    top.apply_translation(TABLE_POS)
    meshes.append(top)
    for k, p, s, yw in zip(scene.kind, scene.pos, scene.size, scene.yaw):
        if k == BOX:
            m = trimesh.creation.box(extents=2 * s)
            T = trimesh.transformations.rotation_matrix(yw, [0, 0, 1])
            m.apply_transform(T)
        elif k == CYLINDER:
            m = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=48)
        elif k == SPHERE:
            m = trimesh.creation.icosphere(subdivisions=3, radius=s[0])
        else:
            continue
        m.apply_translation(p)
        meshes.append(m)
    return meshes


def scene_point_cloud(scene: TabletopScene, n_points: int = 4096, seed: int = 0) -> np.ndarray:
    """(n_points, 6) float32 [xyz, unit normal] sampled uniformly by area on the exposed scene surfaces.

    Exposed means: the table's top face (its sides and bottom are dropped) and obstacle surfaces that are not
    resting on, or inside, the table (points with z < 1 mm are dropped). Deterministic given ``seed``.
    """
    import trimesh

    rng = np.random.default_rng(seed)
    meshes = _primitive_meshes(scene)
    pts, nrm = [], []
    for i, m in enumerate(meshes):
        over = max(4 * n_points, 1000)
        p, fi = trimesh.sample.sample_surface(m, over, seed=int(rng.integers(1 << 31)))
        nn = m.face_normals[fi]
        keep = (nn[:, 2] > 0.99) if i == 0 else (p[:, 2] > 1e-3)
        pts.append(np.asarray(p)[keep])
        nrm.append(np.asarray(nn)[keep])
        pts[-1] = pts[-1]
    areas = np.array([m.area if i else 4 * TABLE_HALF[0] * TABLE_HALF[1] for i, m in enumerate(meshes)])
    # Allocate points per surface by exposed area, then draw from each surface's oversampled pool.
    counts = np.floor(areas / areas.sum() * n_points).astype(int)
    counts[0] += n_points - counts.sum()
    out_p, out_n = [], []
    for c, p, nn in zip(counts, pts, nrm):
        idx = rng.choice(len(p), size=c, replace=len(p) < c)
        out_p.append(p[idx])
        out_n.append(nn[idx])
    return np.concatenate([np.concatenate(out_p), np.concatenate(out_n)], 1).astype(np.float32)


def scene_mjcf(scene: TabletopScene, *, rgba: str = "0.6 0.45 0.3 1") -> str:
    """``<geom>`` elements of the scene (table + obstacles) for a worldbody; contype 0 / conaffinity 1."""

    def f(v):
        return " ".join(f"{x:.9g}" for x in np.asarray(v).reshape(-1))

    out = [
        f'    <geom name="table" type="box" pos="{f(TABLE_POS)}" size="{f(TABLE_HALF)}" '
        f'contype="0" conaffinity="1" rgba="{rgba}"/>\n'
    ]
    for i, (k, p, s, yw) in enumerate(zip(scene.kind, scene.pos, scene.size, scene.yaw)):
        if k == BOX:
            q = f"{np.cos(yw / 2):.9g} 0 0 {np.sin(yw / 2):.9g}"
            out.append(f'    <geom name="obj{i}" type="box" pos="{f(p)}" size="{f(s)}" quat="{q}" ')
        elif k == CYLINDER:
            out.append(f'    <geom name="obj{i}" type="cylinder" pos="{f(p)}" size="{f(s[:2])}" ')
        elif k == SPHERE:
            out.append(f'    <geom name="obj{i}" type="sphere" pos="{f(p)}" size="{s[0]:.9g}" ')
        else:
            continue
        out[-1] += 'contype="0" conaffinity="1" rgba="0.3 0.5 0.8 1"/>\n'
    return "".join(out)
