"""Objects prepared for simulation and guidance: watertight mesh, convex pieces, mass, surface samples, SDF grid.

``build_sim_object(mesh, name)`` turns any triangle mesh (metres) into a ``SimObject`` and caches the result on
disk, keyed by a hash of the input mesh and of the build settings, so a second call only reads an npz.

Object frame: the input mesh's own frame (not re-centred); ``com`` gives the centre of mass in it.

Steps:
  1. Repair: merge duplicate vertices, drop degenerate faces, make winding consistent and outward, fill small
     holes (trimesh). The result is classed ``"watertight"`` (every edge shared by exactly two faces),
     ``"closed_nonmanifold"`` (no boundary edge and every directed edge matched by its reverse, but some edges
     shared by 4 faces; volume, inside/outside and the SDF are still well defined) or, if neither holds, replaced
     by its convex hull (``"convex_hull_fallback"``).
  2. Collision pieces: an already convex mesh (hull volume within 0.1 % of the mesh volume) is one piece, its hull;
     otherwise CoACD (``COACD_SETTINGS``). Every piece is a convex hull of at most
     ``MAX_HULL_VERTICES`` = 64 vertices (MJX limit); larger hulls are reduced by farthest-point selection of their
     vertices, and the resulting inner polytope is scaled about its centroid back to the full hull's volume.
  3. Mass properties at density 1000 kg/m^3 (mass = 1000 * volume; inertia about the COM, object-frame axes).
  4. ``n_points`` area-uniform surface samples with outward face normals (seed ``seed``); any prefix of them is
     itself an area-uniform sample, so ``points[:2048]`` is the 2048-point cloud.
  5. Signed-distance grid (``sdjax.data.sdf.build_sdf_grid``: 64^3, 2 cm padding).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import trimesh

from sdjax.data.sdf import SDFGrid, build_sdf_grid

__all__ = ["SimObject", "build_sim_object", "default_cache_dir", "mesh_hash", "COACD_SETTINGS", "MAX_HULL_VERTICES",
           "DENSITY", "repair_mesh"]

DENSITY = 1000.0  # kg / m^3
MAX_HULL_VERTICES = 64
# DESIGN.md's MJX-friendly CoACD settings, except that CoACD's own hull decimation is off: its decimated pieces lie
# inside the surface (hull volume 0.86 of ycb+orange's), while ``convex_piece``'s farthest-point reduction with a
# volume-matched rescale gives 1.00, and skipping it is faster (orange: 0.5 s instead of 25 s).
COACD_SETTINGS = dict(threshold=0.1, max_convex_hull=16, decimate=False, max_ch_vertex=256, resolution=1000,
                      preprocess_resolution=30, mcts_iterations=60, mcts_nodes=15)
SDF_RESOLUTION = 64
SDF_PAD = 0.02  # m
_BUILD_VERSION = 3  # bump when the build changes, so old cache entries are not reused


@dataclasses.dataclass(frozen=True, eq=False)
class SimObject:
    """A rigid object ready for MuJoCo/MJX simulation and SDF guidance (NumPy fields, SI units).

    Attributes:
      name: object name.
      vertices: (V, 3) float64 watertight (or closed) surface mesh, metres, object frame.
      faces: (F, 3) int64 outward-wound triangles.
      hulls: convex collision pieces, each ``(verts (n, 3) float64, faces (m, 3) int64)`` with n <= 64.
      volume: m^3. mass: kg (= 1000 * volume). com: (3,) centre of mass, metres.
      inertia: (3, 3) inertia tensor about the COM in object-frame axes, kg m^2.
      points: (N, 3) float64 area-uniform surface samples (N = 4096 by default); normals: (N, 3) outward unit normals.
      sdf: SDFGrid, negative inside.
      mesh_hash: sha256 (hex) of the input mesh (vertices as float64, faces as int64), before repair.
      repair: "watertight" | "closed_nonmanifold" | "convex_hull_fallback".
      decomposition: "convex" (one piece, no CoACD) or "coacd".
      build_seconds: seconds the original build took (also when read from the cache).
      from_cache: whether this object was read from the disk cache.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    hulls: tuple
    volume: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    sdf: SDFGrid
    mesh_hash: str = ""
    repair: str = "watertight"
    decomposition: str = "convex"
    build_seconds: float = 0.0
    from_cache: bool = False

    @property
    def num_hull_vertices(self) -> list[int]:
        return [len(v) for v, _ in self.hulls]

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def default_cache_dir() -> Path:
    """``$SDJAX_CACHE/objects`` if ``SDJAX_CACHE`` is set, else ``~/.cache/sdjax/objects``."""
    root = os.environ.get("SDJAX_CACHE")
    return Path(root) / "objects" if root else Path("~/.cache/sdjax/objects").expanduser()


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 hex digest of a mesh's float64 vertices and int64 faces (C order)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, np.int64).tobytes())
    return h.hexdigest()


def _is_closed(mesh: trimesh.Trimesh) -> bool:
    """No boundary edge and every directed edge (a, b) appears as often as (b, a)."""
    e = mesh.edges
    if len(e) == 0:
        return False
    n = len(mesh.vertices) + 1
    fwd = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    rev = np.unique(e[:, 1] * n + e[:, 0], return_counts=True)
    return len(fwd[0]) == len(rev[0]) and np.array_equal(fwd[0], rev[0]) and np.array_equal(fwd[1], rev[1])


def repair_mesh(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, str]:
    """Repair a mesh for simulation; returns (mesh, status) with status as in ``SimObject.repair``."""
    m = trimesh.Trimesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), process=True)
    m.update_faces(m.nondegenerate_faces())
    m.remove_unreferenced_vertices()
    trimesh.repair.fix_winding(m)
    trimesh.repair.fill_holes(m)
    if m.is_watertight:
        status = "watertight"
    elif _is_closed(m):
        status = "closed_nonmanifold"
    else:
        return m.convex_hull, "convex_hull_fallback"
    if m.volume < 0:
        m.invert()
    return m, status


def _fps_indices(x: np.ndarray, k: int) -> np.ndarray:
    """Deterministic farthest-point selection of k rows of x (starting from the point farthest from the mean)."""
    sel = [int(np.argmax(np.linalg.norm(x - x.mean(0), axis=1)))]
    d = np.linalg.norm(x - x[sel[0]], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        sel.append(i)
        d = np.minimum(d, np.linalg.norm(x - x[i], axis=1))
    return np.asarray(sel)


def convex_piece(points: np.ndarray, max_vertices: int = MAX_HULL_VERTICES) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of points with at most ``max_vertices`` vertices; returns (verts (n, 3), faces (m, 3))."""
    hull = trimesh.convex.convex_hull(np.asarray(points, np.float64))
    if len(hull.vertices) > max_vertices:
        keep = _fps_indices(np.asarray(hull.vertices), max_vertices)
        small = trimesh.convex.convex_hull(np.asarray(hull.vertices)[keep])
        # The selected vertices span an inner polytope; scale it about its centroid to the full hull's volume so
        # the collision surface straddles the true one instead of lying wholly inside it.
        c = small.center_mass
        s = (hull.volume / small.volume) ** (1.0 / 3.0)
        hull = trimesh.Trimesh(c + s * (np.asarray(small.vertices) - c), small.faces, process=False)
    return np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64)


def _decompose(mesh: trimesh.Trimesh, coacd_settings: dict) -> tuple[list, str]:
    hull = mesh.convex_hull
    if hull.volume - mesh.volume <= 1e-3 * hull.volume:
        return [convex_piece(mesh.vertices)], "convex"
    import coacd  # local import: only needed for non-convex meshes

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **coacd_settings)
    return [convex_piece(v) for v, _ in parts], "coacd"


def _params_key(seed, n_points, sdf_resolution, coacd_settings) -> str:
    return json.dumps(dict(v=_BUILD_VERSION, seed=seed, n_points=n_points, sdf_n=sdf_resolution, pad=SDF_PAD,
                           coacd=coacd_settings, density=DENSITY), sort_keys=True)


def _save(path: Path, obj: SimObject, *, compact: bool = False) -> None:
    """Write ``obj`` to ``path`` (npz). ``compact``: a transport form for object bundles (compressed, float32
    geometry, no SDF values: :func:`_load` rebuilds the grid from the stored mesh, 1-3 s per object on a CPU,
    bit-identical to the grid built from the float64 mesh up to the float32 rounding of the vertices)."""
    hv = [v for v, _ in obj.hulls]
    hf = [f for _, f in obj.hulls]
    f32 = (lambda a: np.asarray(a, np.float32)) if compact else np.asarray
    i32 = (lambda a: np.asarray(a, np.int32)) if compact else np.asarray
    arrays = dict(vertices=f32(obj.vertices), faces=i32(obj.faces),
                  hull_verts=np.concatenate(hv), hull_faces=np.concatenate(hf),
                  hull_nv=np.array([len(v) for v in hv]), hull_nf=np.array([len(f) for f in hf]),
                  volume=obj.volume, mass=obj.mass, com=obj.com, inertia=obj.inertia, points=f32(obj.points),
                  normals=f32(obj.normals), sdf_origin=obj.sdf.origin, sdf_spacing=obj.sdf.spacing)
    meta = dict(mesh_hash=obj.mesh_hash, repair=obj.repair, decomposition=obj.decomposition,
                build_seconds=obj.build_seconds)
    if compact:
        meta["sdf_resolution"] = int(obj.sdf.values.shape[0])
    else:
        arrays["sdf_values"] = obj.sdf.values
    tmp = path.with_suffix(f".{os.getpid()}-{threading.get_ident()}.tmp.npz")  # writers never share a tmp file
    (np.savez_compressed if compact else np.savez)(tmp, meta=json.dumps(meta), **arrays)
    os.replace(tmp, path)  # atomic: a half-written cache file is never read


def _load(path: Path, name: str) -> SimObject:
    z = np.load(path)
    nv, nf = np.cumsum(z["hull_nv"])[:-1], np.cumsum(z["hull_nf"])[:-1]
    hulls = tuple(zip(np.split(z["hull_verts"], nv), np.split(z["hull_faces"], nf)))
    meta = json.loads(str(z["meta"]))
    vertices, faces = np.asarray(z["vertices"], np.float64), np.asarray(z["faces"], np.int64)
    if "sdf_values" in z.files:
        sdf = SDFGrid(origin=z["sdf_origin"], spacing=z["sdf_spacing"], values=z["sdf_values"])
    else:  # compact bundle entry: rebuild the grid exactly as build_sim_object does
        sdf = build_sdf_grid(vertices, faces, n=meta["sdf_resolution"], pad=SDF_PAD, seed=0)
    return SimObject(name=name, vertices=vertices, faces=faces, hulls=hulls, volume=float(z["volume"]),
                     mass=float(z["mass"]), com=z["com"], inertia=z["inertia"],
                     points=np.asarray(z["points"], np.float64), normals=np.asarray(z["normals"], np.float64),
                     sdf=sdf,
                     mesh_hash=meta["mesh_hash"], repair=meta["repair"], decomposition=meta["decomposition"],
                     build_seconds=meta["build_seconds"], from_cache=True)


def build_sim_object(mesh: trimesh.Trimesh, name: str, *, cache_dir: str | os.PathLike | None = None, seed: int = 0,
                     n_points: int = 4096, sdf_resolution: int = SDF_RESOLUTION, coacd_settings: dict | None = None,
                     use_cache: bool = True) -> SimObject:
    """Build (or read from the disk cache) the SimObject of a mesh given in metres.

    Args:
      mesh: trimesh.Trimesh in metres (any frame; it becomes the object frame).
      name: object name stored in the result.
      cache_dir: cache folder (default ``default_cache_dir()``). use_cache: False to neither read nor write it.
      seed: seed of the surface samples and of CoACD. n_points: number of surface samples.
      sdf_resolution: SDF grid points per axis. coacd_settings: override ``COACD_SETTINGS``.
    Returns:
      SimObject.
    Raises:
      ValueError: if the mesh is empty, not finite, or implausibly sized for metres (extent > 2 m or < 2 mm).
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh: expected trimesh.Trimesh, got {type(mesh).__name__}")
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    if len(v) < 4 or len(f) < 4 or not np.all(np.isfinite(v)):
        raise ValueError(f"mesh {name!r}: need >= 4 finite vertices and >= 4 faces, got {v.shape}, {f.shape}")
    ext = float((v.max(0) - v.min(0)).max())
    if not 2e-3 <= ext <= 2.0:
        raise ValueError(f"mesh {name!r}: largest extent {ext:.4g} is not plausible in metres (expected 2 mm - 2 m);"
                         " scale it to metres first")
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    settings = dict(COACD_SETTINGS if coacd_settings is None else coacd_settings)
    h = mesh_hash(v, f)
    key = hashlib.sha256((h + _params_key(seed, n_points, sdf_resolution, settings)).encode()).hexdigest()[:24]
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"{key}.npz"
    if use_cache and path.exists():
        return _load(path, name)

    t0 = time.perf_counter()
    m, status = repair_mesh(mesh)
    hulls, decomposition = _decompose(m, {"seed": seed, **settings})
    mp = trimesh.Trimesh(m.vertices, m.faces, process=False)
    mp.density = DENSITY
    props = mp.mass_properties
    pts, fid = trimesh.sample.sample_surface(mp, n_points, seed=seed)
    normals = np.asarray(mp.face_normals[fid], np.float64)
    sdf = build_sdf_grid(mp.vertices, mp.faces, n=sdf_resolution, pad=SDF_PAD, seed=seed)
    obj = SimObject(name=name, vertices=np.asarray(mp.vertices, np.float64), faces=np.asarray(mp.faces, np.int64),
                    hulls=tuple(hulls), volume=float(props.volume), mass=float(props.mass),
                    com=np.asarray(props.center_mass, np.float64), inertia=np.asarray(props.inertia, np.float64),
                    points=np.asarray(pts, np.float64), normals=normals, sdf=sdf, mesh_hash=h, repair=status,
                    decomposition=decomposition, build_seconds=time.perf_counter() - t0)
    if use_cache:
        cache.mkdir(parents=True, exist_ok=True)
        _save(path, obj)
    return obj
