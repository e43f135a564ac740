"""Scene-conditioned pose generation with the built-in body: representation, dataset, guidance, sampling, metrics.

Representation. One pose is the built-in body's 27-D vector ``[transl 3 (m), root axis-angle 3 (rad), joints 21
(rad)]`` (:mod:`sdjax.bodies.builtin`), min-max normalised per dimension to [-1, 1] with bounds ``xmin``/``xmax``
(27,) fitted on the training poses (with a margin, and over z-rotations when training rotates the rooms). The
diffusion model sees ``x (1, 27)`` (L = 1).

Dataset. Procedural rooms from :func:`sdjax.data.indoor_scenes.generate_scene` (room ``k`` uses
``np.random.default_rng([seed, k])``), posed by the generator of :mod:`sdjax.data.human_scenes` (sit on seats, lie
on beds, stand on the floor; refined on A6 + A7 + prior, kept only if non-collision and contact pass). The first
``n_rooms - n_test`` rooms are the training rooms, the last ``n_test`` the unseen test rooms. Rooms are cached as
``<cache>/pose_scenes/<key>/<name>.npz`` with a ``meta.json`` written last (a folder with it is complete); the key
hashes every setting, so a changed setting builds a new folder. ``cache`` is ``$SDJAX_CACHE`` or ``~/.cache/sdjax``.

Guidance (SceneDiffuser's pose optimizer, reference 7.3): phi(x) = -(alpha_1 A6 + alpha_2 A7) of the un-normalised
pose, alpha = 1.0 / 0.02, contact with true distances and the 15-degree downward-normal mask, per sample, gradient
w.r.t. the normalised x, clipped at 0.1 then scaled by lambda = 2.5 (``div_var``, no variance factor).

Sampling encodes the room once (B = 1) and broadcasts the scene tokens to the K samples; the room's SDF grid and
guidance points are jit arguments closed over by the guide (unbatched), so one compiled program serves every room.

Metrics (reference 7.4) per room over K samples: APD / std of translation, of the other 24 parameters and of
``N_MARKERS`` fixed body vertices (zero translation); the paper's non-collision score (fraction of scene points
outside the body), a vertex-side variant (fraction of body vertices with scene SDF >= 0), and contact at 0.02 m by
TRUE distance to the room's stored surface samples.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sdjax import diffusion
from sdjax.bodies.builtin import POSE_DIM, BuiltinBody
from sdjax.data.scene_sdf import SceneSDF, boxes_sdf_grid
from sdjax.tasks.human.body import body_pose_dim, body_surface
from sdjax.tasks.human.metrics import contact_scores, diversity, non_collision_score, non_collision_sdf_score
from sdjax.tasks.human.objectives import HumanGuidanceWeights, collision_loss, contact_loss, pose_objective

__all__ = ["PoseDataConfig", "PoseRoom", "RoomBox", "build_pose_dataset", "load_pose_split", "cache_root",
           "fit_bounds", "normalize", "denormalize", "rotate_poses_z", "PoseTrainData", "room_sdf",
           "marker_indices", "make_pose_loss", "make_room_sampler", "pose_metrics", "N_MARKERS"]

N_MARKERS = 67  # as many as SceneDiffuser's SSM2 marker set


def cache_root() -> Path:
    """``$SDJAX_CACHE`` or ``~/.cache/sdjax``."""
    return Path(os.environ.get("SDJAX_CACHE", Path.home() / ".cache" / "sdjax"))


# ------------------------------------------------------------------------------------------------- dataset

@dataclasses.dataclass(frozen=True)
class PoseDataConfig:
    """Dataset settings (every field is part of the cache key).

    Attributes:
      n_rooms: rooms in all; the last ``n_test`` are the unseen test rooms.
      n_test: test rooms.
      seed: master seed (room k: ``default_rng([seed, k])``; its poses: generator seed ``seed * 1000 + k``).
      scene_points: stored surface samples per room (the model draws ``model.n_points`` of them; contact is
        evaluated against all of them, as the generator's contact check is).
      candidates: generator candidates per support. steps: generator refinement steps.
      max_splits: room subdivision depth of the scene generator.
      gen_points: nearest room points the generator's contact term and check use per support.
    """

    n_rooms: int = 24
    n_test: int = 4
    seed: int = 2023
    scene_points: int = 65536
    candidates: int = 8
    steps: int = 150
    max_splits: int = 2
    gen_points: int = 4096

    def key(self) -> str:
        return hashlib.sha1(json.dumps(dataclasses.asdict(self), sort_keys=True).encode()).hexdigest()[:10]

    def names(self) -> tuple[list[str], list[str]]:
        if not (0 < self.n_test < self.n_rooms):
            raise ValueError(f"n_test: expected 0 < n_test < n_rooms, got n_test={self.n_test}, n_rooms={self.n_rooms}")
        n_train = self.n_rooms - self.n_test
        return [f"room{k:04d}" for k in range(n_train)], [f"room{600 + k:04d}" for k in range(self.n_test)]


@dataclasses.dataclass(frozen=True)
class RoomBox:
    """A furniture/wall box (duck-typed like :class:`sdjax.data.indoor_scenes.Box` for ``boxes_sdf_grid``)."""

    center: tuple
    size: tuple
    yaw: float
    label: int


@dataclasses.dataclass(frozen=True)
class PoseRoom:
    """One cached room with its poses.

    Attributes:
      name: room id. points: (N, 3) float32 surface samples, m. colors: (N, 3) uint8 rgb.
      boxes: tuple of RoomBox. floor_z: floor height, m. bounds: (xmin, xmax, ymin, ymax), m.
      poses: (K, 27) float32 generated poses. kind: (K,) str, 'sit' / 'lie' / 'stand'.
    """

    name: str
    points: np.ndarray
    colors: np.ndarray
    boxes: tuple
    floor_z: float
    bounds: tuple
    poses: np.ndarray
    kind: np.ndarray

    def features(self, use_color: bool = True) -> np.ndarray:
        """(N, 6) xyz + rgb/255 (or (N, 3) xyz) float32."""
        if not use_color:
            return self.points.astype(np.float32)
        return np.concatenate([self.points, self.colors / 255.0], 1).astype(np.float32)


def _save_room(path: Path, scene, poses: dict) -> None:
    b = scene.boxes
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp, points=scene.points.astype(np.float32), colors=scene.colors.astype(np.uint8),
        box_center=np.asarray([x.center for x in b], np.float32).reshape(-1, 3),
        box_size=np.asarray([x.size for x in b], np.float32).reshape(-1, 3),
        box_yaw=np.asarray([x.yaw for x in b], np.float32), box_label=np.asarray([x.label for x in b], np.int32),
        floor_z=np.float32(scene.floor_z), bounds=np.asarray(scene.bounds, np.float32),
        poses=poses["poses"].astype(np.float32), kind=np.asarray(poses["kind"], dtype="U5"))
    os.replace(tmp, path)


def _load_room(path: Path) -> PoseRoom:
    z = np.load(path)
    boxes = tuple(RoomBox(tuple(map(float, c)), tuple(map(float, s)), float(y), int(lab))
                  for c, s, y, lab in zip(z["box_center"], z["box_size"], z["box_yaw"], z["box_label"]))
    return PoseRoom(name=path.stem, points=z["points"], colors=z["colors"], boxes=boxes, floor_z=float(z["floor_z"]),
                    bounds=tuple(map(float, z["bounds"])), poses=z["poses"], kind=z["kind"])


def _generate_room_poses(body, scene, seed: int, gen_cfg, refine):
    """The driver of :func:`sdjax.data.human_scenes.generate_poses` with one shared compiled refiner."""
    from sdjax.data import human_scenes as hs

    rng = np.random.default_rng(seed)
    keep_x, keep_k, tried = [], [], 0
    lo, hi = np.asarray(body.lower), np.asarray(body.upper)
    for sup in hs.find_supports(scene, rng):
        base = hs.template_pose(body, sup.kind, sup.yaw)
        cands = []
        for _ in range(gen_cfg.candidates):
            x = base.copy()
            if sup.kind != "lie":
                x[5] += rng.normal(0, gen_cfg.jitter_yaw)
            x[6:] = np.clip(x[6:] + rng.normal(0, gen_cfg.jitter_joint, 21), lo, hi)
            x = hs._place(body, x, sup)
            x[:2] += rng.normal(0, gen_cfg.jitter_transl, 2)
            cands.append(x)
        sdf, pts = hs._local_scene(scene, sup.center, gen_cfg)
        xs, nc, ct = refine(jnp.asarray(np.stack(cands), jnp.float32), sdf, jnp.asarray(pts))
        xs, nc, ct = np.asarray(xs), np.asarray(nc), np.asarray(ct)
        tried += len(xs)
        ok = (nc >= gen_cfg.min_non_collision) & (ct > 0.5) & np.all(np.isfinite(xs), axis=1)
        keep_x.append(xs[ok])
        keep_k += [sup.kind] * int(ok.sum())
    poses = np.concatenate(keep_x).astype(np.float32) if keep_x else np.zeros((0, POSE_DIM), np.float32)
    return {"poses": poses, "kind": np.asarray(keep_k, dtype="U5"), "tried": tried}


def build_pose_dataset(cfg: PoseDataConfig = PoseDataConfig(), cache_dir: str | os.PathLike | None = None, *,
                       verbose: bool = False) -> Path:
    """Synthesise (or reuse) the pose dataset; returns its folder ``<cache_dir>/<cfg.key()>``.

    Args:
      cfg: dataset settings. cache_dir: root (default ``cache_root() / "pose_scenes"``).
      verbose: print one line per room.
    Returns:
      the dataset folder, holding one ``<room>.npz`` per room and ``meta.json``.
    """
    from sdjax.bodies.builtin import load_builtin_body
    from sdjax.data import human_scenes as hs
    from sdjax.data.indoor_scenes import generate_scene

    root = Path(cache_dir) if cache_dir else cache_root() / "pose_scenes"
    out = root / cfg.key()
    if (out / "meta.json").exists():
        return out
    out.mkdir(parents=True, exist_ok=True)
    train, test = cfg.names()
    body = load_builtin_body()
    gen_cfg = hs.PoseGenConfig(candidates=cfg.candidates, steps=cfg.steps, n_points=cfg.gen_points)
    refine = hs._make_refiner(body, gen_cfg)
    stats = {}
    for k, name in enumerate(train + test):
        path = out / f"{name}.npz"
        if path.exists():  # resume an interrupted build
            r = _load_room(path)
            stats[name] = {"poses": int(len(r.poses))}
            continue
        t0 = time.perf_counter()
        scene = generate_scene(np.random.default_rng([cfg.seed, k]), name=name, n_points=cfg.scene_points,
                               max_splits=cfg.max_splits)
        res = _generate_room_poses(body, scene, cfg.seed * 1000 + k, gen_cfg, refine)
        _save_room(path, scene, res)
        kinds = {kd: int(np.sum(res["kind"] == kd)) for kd in ("sit", "lie", "stand")}
        stats[name] = {"poses": int(len(res["poses"])), "tried": int(res["tried"]), **kinds}
        if verbose:
            print(f"pose_scenes data: {name} ({k + 1}/{cfg.n_rooms}) {stats[name]} in {time.perf_counter() - t0:.1f} s",
                  flush=True)
    meta = {"config": dataclasses.asdict(cfg), "train": train, "test": test, "rooms": stats,
            "generator": dataclasses.asdict(gen_cfg)}
    tmp = out / "meta.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2))
    os.replace(tmp, out / "meta.json")
    return out


def load_pose_split(data_dir: str | os.PathLike, split: str) -> list[PoseRoom]:
    """Rooms of ``split`` ('train' or 'test') of a dataset folder from :func:`build_pose_dataset`."""
    if split not in ("train", "test"):
        raise ValueError(f"split: expected 'train' or 'test', got {split!r}")
    d = Path(data_dir)
    if not (d / "meta.json").exists():
        raise FileNotFoundError(f"{d}: no meta.json; build the dataset with build_pose_dataset first")
    meta = json.loads((d / "meta.json").read_text())
    return [_load_room(d / f"{n}.npz") for n in meta[split]]


# ------------------------------------------------------------------------------------------ representation

def rotate_poses_z(poses: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotate poses (B, 27) about the world z axis through the origin by theta (B,) rad (NumPy).

    The torso origin (transl) rotates with the room and the root rotation becomes Rz(theta) R; joints are unchanged.
    """
    from scipy.spatial.transform import Rotation

    poses = np.asarray(poses, np.float64)
    theta = np.broadcast_to(np.asarray(theta, np.float64), poses.shape[:1])
    c, s = np.cos(theta), np.sin(theta)
    out = poses.copy()
    out[:, 0] = c * poses[:, 0] - s * poses[:, 1]
    out[:, 1] = s * poses[:, 0] + c * poses[:, 1]
    out[:, 3:6] = (Rotation.from_euler("z", theta[:, None]) * Rotation.from_rotvec(poses[:, 3:6])).as_rotvec()
    return out


def fit_bounds(poses: np.ndarray, *, rotate: bool = True, margin: float = 0.05, n_angles: int = 16
               ) -> tuple[np.ndarray, np.ndarray]:
    """Min-max bounds (27,), (27,) of the training poses (K, 27), widened by ``margin`` of each range (+1e-3).

    With ``rotate`` the bounds also cover every pose rotated about z by ``n_angles`` angles in [-pi, pi).
    """
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != POSE_DIM or len(poses) == 0:
        raise ValueError(f"poses: expected (K > 0, {POSE_DIM}), got {poses.shape}")
    allp = [poses]
    if rotate:
        for th in np.linspace(-np.pi, np.pi, n_angles, endpoint=False):
            allp.append(rotate_poses_z(poses, np.full(len(poses), th)))
    allp = np.concatenate(allp)
    lo, hi = allp.min(0), allp.max(0)
    pad = margin * (hi - lo) + 1e-3
    return (lo - pad).astype(np.float32), (hi + pad).astype(np.float32)


def normalize(x, xmin, xmax):
    """Pose (..., 27) -> [-1, 1] per dimension (works for NumPy and JAX arrays)."""
    return 2.0 * (x - xmin) / (xmax - xmin) - 1.0


def denormalize(x, xmin, xmax):
    """Inverse of :func:`normalize`."""
    return (x + 1.0) * 0.5 * (xmax - xmin) + xmin


class PoseTrainData:
    """``batch(rng, B)`` -> {'x' (B, 1, 27) normalised, 'points' (B, N, C)} float32 for :func:`sdjax.train.train`.

    Each item is one pose of one training room, with ``n_points`` random points of that room (xyz + rgb/255);
    with ``rotate`` the pose and the room rotate together about z by a uniform angle (the original's
    ``RandomRotation``).

    Args:
      rooms: training rooms. xmin, xmax: (27,) normalisation bounds (default: :func:`fit_bounds` of the poses).
      n_points: points per item. rotate: z-rotation augmentation. use_color: c = 6 (else 3).
    """

    KINDS = ("sit", "lie", "stand")  # item kinds counted in metadata()

    def __init__(self, rooms: list[PoseRoom], *, n_points: int, rotate: bool = True, use_color: bool = True,
                 xmin=None, xmax=None):
        rooms = [r for r in rooms if len(r.poses)]
        if not rooms:
            raise ValueError(f"rooms: expected at least one room with {self._ITEMS}")
        for r in rooms:
            if len(r.points) < n_points:
                raise ValueError(f"room {r.name}: {len(r.points)} points < n_points = {n_points}")
        self.rooms, self.n_points, self.rotate, self.use_color = rooms, n_points, rotate, use_color
        self.poses = np.concatenate([r.poses for r in rooms]).astype(np.float64)
        self.room_of = np.concatenate([np.full(len(r.poses), i) for i, r in enumerate(rooms)])
        if xmin is None or xmax is None:
            xmin, xmax = self._fit_bounds(self.poses, rotate=rotate)
        self.xmin, self.xmax = np.asarray(xmin, np.float32), np.asarray(xmax, np.float32)
        self.feats = [r.features(use_color) for r in rooms]

    _ITEMS = "poses"

    @staticmethod
    def _fit_bounds(items, *, rotate):
        return fit_bounds(items, rotate=rotate)

    @staticmethod
    def _rotate_z(items, theta):
        return rotate_poses_z(items, theta)

    def _to_x(self, items) -> np.ndarray:
        """Normalised model input of rotated items: (B, 1, 27) for poses."""
        return normalize(items, self.xmin, self.xmax).astype(np.float32)[:, None, :]

    def __len__(self) -> int:
        return len(self.poses)

    def metadata(self) -> dict:
        kinds = np.concatenate([r.kind for r in self.rooms])
        return {"xmin": self.xmin.tolist(), "xmax": self.xmax.tolist(), "n_items": int(len(self.poses)),
                "n_rooms": len(self.rooms), "kinds": {k: int(np.sum(kinds == k)) for k in self.KINDS}}

    def batch(self, rng: np.random.Generator, batch_size: int) -> dict:
        idx = rng.integers(len(self.poses), size=batch_size)
        th = rng.uniform(-np.pi, np.pi, batch_size) if self.rotate else np.zeros(batch_size)
        items = self._rotate_z(self.poses[idx], th)
        c, s = np.cos(th), np.sin(th)
        pts = np.empty((batch_size, self.n_points, self.feats[0].shape[1]), np.float32)
        for b in range(batch_size):
            f = self.feats[self.room_of[idx[b]]]
            p = f[rng.choice(len(f), self.n_points, replace=False)]
            x, y = p[:, 0].copy(), p[:, 1].copy()
            p[:, 0], p[:, 1] = c[b] * x - s[b] * y, s[b] * x + c[b] * y
            pts[b] = p
        return {"x": self._to_x(items), "points": pts}


# ------------------------------------------------------------------------------------- guidance + sampling

def room_sdf(room: PoseRoom, dim: int = 96, pad: float = 0.3) -> SceneSDF:
    """Exact box-union SDF of a room (walls, furniture, floor half-space) on a dim^3 grid over its bounds."""
    x0, x1, y0, y1 = room.bounds
    lo = [x0 - pad, y0 - pad, room.floor_z - pad]
    hi = [x1 + pad, y1 + pad, room.floor_z + 2.5 + pad]
    return boxes_sdf_grid(room.boxes, room.floor_z, lo, hi, dim)


def marker_indices(body: BuiltinBody, n: int = N_MARKERS, seed: int = 0) -> np.ndarray:
    """(n,) fixed body-vertex indices used as markers (a seeded choice, sorted)."""
    return np.sort(np.random.default_rng(seed).choice(body.num_vertices, n, replace=False))


def make_pose_loss(body: BuiltinBody, xmin, xmax, weights: HumanGuidanceWeights = HumanGuidanceWeights()):
    """``loss(x_norm (D,), sdf, points (M, 3), room_points (N, 3) | None) -> ()`` for one pose (lower is better).

    ``body`` is the built-in body (D = 27) or an :class:`~sdjax.bodies.smplx_body.SMPLXBody` (D = 79).

    :func:`~sdjax.tasks.human.objectives.pose_objective` of the un-normalised pose: alpha_1 A6 + alpha_2 A7
    (+ ``weights.scene_points`` x the scene-point penetration). A7 uses ``points``; the scene-point term takes
    the ``weights.near_points`` of ``room_points`` (default ``points``) nearest the body.
    """
    ci = jnp.asarray(np.nonzero(np.asarray(body.contact_mask))[0])
    lo, hi = jnp.asarray(xmin, jnp.float32), jnp.asarray(xmax, jnp.float32)

    def loss(x, sdf, pts, room_pts=None):
        v, n = body_surface(body, denormalize(x, lo, hi))
        return pose_objective(v, n, ci, sdf, pts, weights, room_pts)

    return loss


GUIDE_UNITS = ("normalised", "physical")


def guide_precondition(xmin, xmax, units: str):
    """The guide's diagonal ``precondition`` (1, D) for ``units`` (None for "normalised", the paper's).

    "physical": P = 2 / (xmax - xmin), so the gradient is clipped and scaled in metres and radians rather than per
    normalised unit. With room-wide translation bounds (about +-4.5 m under z-rotation) the paper's step of
    lambda x 0.1 normalised units moves a body up to about 1.1 m sideways per denoising step, which the contact
    threshold of 0.02 m cannot survive; in physical units the step is lambda x 0.1 = 0.25 m (or rad) at most.
    """
    if units not in GUIDE_UNITS:
        raise ValueError(f"guide units: expected one of {GUIDE_UNITS}, got {units!r}")
    if units == "normalised":
        return None
    return (2.0 / (np.asarray(xmax, np.float64) - np.asarray(xmin, np.float64)))[None, :]


def guide_box(dim: int, joint_bounds: bool):
    """The guide's ``box`` for a D-dim pose: None, or every dim after the root (translation 3, orientation 3) kept
    inside the normalisation bounds [-1, 1] (the training data's range plus its margin), root dims free."""
    if not joint_bounds:
        return None
    lo = np.r_[np.full(6, -np.inf), np.full(dim - 6, -1.0)][None, :]
    return (lo, -lo)


def make_room_sampler(module, schedule, body: BuiltinBody, xmin, xmax, *, scale: float = 2.5, clip: float = 0.1,
                      weights: HumanGuidanceWeights = HumanGuidanceWeights(), mode: str = "div_var",
                      units: str = "normalised", joint_bounds: bool = False):
    """A jitted ``sample(points (1, N, C), sdf, guide_points (M, 3), key, batch, guided, room_points=None)
    -> x (batch, 1, D)`` (D = 27 for the built-in body, 79 for SMPL-X).

    The room is encoded once and its tokens broadcast to the batch. With ``guided`` (static) the posterior mean
    takes the pose-optimizer step of SceneDiffuser (clip 0.1 before scaling by lambda = ``scale``, ``div_var``)
    on phi = -(alpha_1 A6 + alpha_2 A7 [+ the scene-point term over ``room_points``, see
    :func:`make_pose_loss`]). ``batch`` is static. ``mode`` and ``units`` (:func:`guide_precondition`) default to
    the paper's: no variance factor, the gradient clipped per normalised unit. ``joint_bounds`` keeps the guided
    joint angles inside the training range (:func:`guide_box`; off in the paper).
    """
    from flax import nnx

    graphdef, state = nnx.split(module)
    loss = make_pose_loss(body, xmin, xmax, weights)
    dim = body_pose_dim(body)
    precond, box = guide_precondition(xmin, xmax, units), guide_box(dim, joint_bounds)

    def eps_fn(st, x_t, t, cond):
        return nnx.merge(graphdef, st)(x_t, t, cond["context"])

    def run(st, points, sdf, gpts, rpts, key, batch, guided):
        ctx = nnx.merge(graphdef, st).condition(points)
        ctx = jnp.broadcast_to(ctx, (batch,) + ctx.shape[1:])
        guides = ()
        if guided:
            # the room arrays are closed over (unbatched under the guide's vmap), so one program serves every room
            guides = (diffusion.Guide(lambda x, _c: -loss(x[0], sdf, gpts, rpts), scale=scale, mode=mode,
                                      clip=clip, clip_order="before_scale", precondition=precond, box=box),)
        return diffusion.sample_ddpm(eps_fn, st, schedule, {"context": ctx}, key, (batch, 1, dim),
                                     guides=guides)

    jitted = jax.jit(run, static_argnames=("batch", "guided"))

    def sample(points, sdf, guide_points, key, batch: int, guided: bool, room_points=None):
        points = jnp.asarray(points, jnp.float32)
        if points.ndim != 3 or points.shape[0] != 1:
            raise ValueError(f"points: expected (1, N, C) for one room, got {points.shape}")
        gp = jnp.asarray(guide_points, jnp.float32)
        rp = gp if room_points is None else jnp.asarray(room_points, jnp.float32)
        return jitted(state, points, sdf, gp, rp, key, int(batch), bool(guided))

    return sample


def _metrics_fn(body: BuiltinBody, markers: np.ndarray, weights: HumanGuidanceWeights, dense_non_collision: bool):
    ci = jnp.asarray(np.nonzero(np.asarray(body.contact_mask))[0])
    mk = jnp.asarray(markers)

    def one(x, sdf, eval_pts):
        v, n = body_surface(body, x)
        v0, _ = body_surface(body, x.at[:3].set(0.0))
        a7 = contact_loss(v[ci], n[ci], eval_pts, degree_threshold=weights.degree_threshold,
                          squared_distance=weights.squared_distance)
        # the dense (N, V) scene-point test fits the built-in body; SMPL-X's is scored on the host (a KD-tree)
        nc = non_collision_score(eval_pts, v, n) if dense_non_collision else jnp.zeros((), jnp.float32)
        gap, ct, cc = contact_scores(v[ci], v, eval_pts, sdf)
        out = (nc, non_collision_sdf_score(v, sdf), ct, collision_loss(v, sdf), a7, v0[mk], cc, gap)
        return out + ((v, n) if not dense_non_collision else ())

    @jax.jit
    def run(xs, sdf, eval_pts):
        return jax.lax.map(lambda x: one(x, sdf, eval_pts), xs)

    return run


def pose_metrics(body: BuiltinBody, poses: np.ndarray, sdf: SceneSDF, eval_points: np.ndarray,
                 markers: np.ndarray | None = None, weights: HumanGuidanceWeights = HumanGuidanceWeights(),
                 _cache: dict = {}) -> dict:  # noqa: B006 (compiled-fn cache)
    """Metrics of one room's K samples (un-normalised poses (K, D); D = 27 built-in, 79 SMPL-X).

    Args:
      poses: (K, D). sdf: the room's SDF. eval_points: (N, 3) room surface samples for non-collision and contact.
      markers: (M,) vertex indices (default :func:`marker_indices`). weights: contact-objective settings.
    Returns:
      dict with apd_/std_ transl, params, markers; non_collision (paper, scene-point side); non_collision_sdf
      (body-vertex side); contact (0.02 m, true distance); contact_clean (contact with no vertex deeper than
      0.02 m in the SDF, :func:`~sdjax.tasks.human.metrics.clean_contact_score`); contact_gap (median over the
      samples of the nearest distance, m, from a contact-part vertex to eval_points: below 0.02 the median body
      touches; above it, how far the bodies stop short); objective_collision (mean A6,
      m) and objective_contact (mean A7 against eval_points, m); objective (alpha-weighted sum); finite (fraction of
      finite samples). Non-finite samples count as colliding with no contact and are left out of the means.
    """
    poses = np.asarray(poses, np.float32)
    dim = body_pose_dim(body)
    if poses.ndim != 2 or poses.shape[1] != dim:
        raise ValueError(f"poses: expected (K, {dim}), got {poses.shape}")
    markers = marker_indices(body) if markers is None else np.asarray(markers)
    dense = isinstance(body, BuiltinBody)
    key = (id(body), markers.tobytes(), weights)
    if key not in _cache:
        _cache.clear()
        _cache[key] = _metrics_fn(body, markers, weights, dense)
    ok = np.all(np.isfinite(poses), axis=1)
    safe = np.where(ok[:, None], poses, 0.0).astype(np.float32)
    res = [np.asarray(a) for a in _cache[key](jnp.asarray(safe), sdf, jnp.asarray(eval_points, jnp.float32))]
    nc, ncs, ct, coll, a7, mk, cc, gap = res[:8]
    if not dense:  # the paper's score by nearest body vertex (KD-tree), per sample
        from sdjax.tasks.human.motion import paper_non_collision

        pts = np.asarray(eval_points, np.float64)
        nc = np.array([paper_non_collision(pts, res[8][k], res[9][k]) for k in range(len(poses))])
    nc, ncs, ct, cc = (np.where(ok, a, 0.0) for a in (nc, ncs, ct, cc))
    p = poses[ok]
    out = diversity(p[:, :3], p[:, 3:], mk[ok]) if ok.sum() >= 2 else dict(
        apd_transl=0.0, std_transl=0.0, apd_params=0.0, std_params=0.0, apd_markers=0.0, std_markers=0.0)
    mean_ok = lambda a: float(a[ok].mean()) if ok.any() else float("nan")  # noqa: E731
    out.update(non_collision=float(nc.mean()), non_collision_sdf=float(ncs.mean()), contact=float(ct.mean()),
               contact_clean=float(cc.mean()),
               contact_gap=float(np.median(gap[ok])) if ok.any() else float("nan"),
               objective_collision=mean_ok(coll), objective_contact=mean_ok(a7),
               objective=weights.collision * mean_ok(coll) + weights.contact * mean_ok(a7), finite=float(ok.mean()))
    return out
