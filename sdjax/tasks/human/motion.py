"""Scene-conditioned motion generation with the built-in body: representation, dataset, guidance, sampling, metrics.

Representation. A motion is ``frames`` (60) built-in-body poses ``[transl 3, root axis-angle 3, joints 21]``
(:mod:`sdjax.bodies.builtin`), the absolute representation of SceneDiffuser's motion task (reference 7.1), with the
root axis-angle unwrapped in time (:func:`sdjax.data.human_motion.unwrap_rotvec`) so that a turn through +-pi
stays continuous. Each dimension is min-max normalised to [-1, 1] with bounds ``xmin``/``xmax`` (27,) shared by all
frames, fitted on the training motions (over z-rotations when training rotates the rooms). The diffusion model
sees ``x (60, 27)`` with a position embedding. With ``observation`` the first frame is given (replacement
inpainting, :class:`sdjax.diffusion.Observation`) in training and sampling.

Dataset. The rooms of :mod:`sdjax.tasks.human.pose` (the same procedural generator, seeds and cache layout) with
motions from :func:`sdjax.data.human_motion.generate_motions` (walk, sit, rise, stand; refined on A6 + contact +
A8 + prior, kept only if the non-collision and contact checks pass), cached as
``<cache>/motion_scenes/<key>/<room>.npz`` (``poses`` holds the motions, (K, 60, 27)) with ``meta.json`` written
last.

Guidance (SceneDiffuser's motion optimizer, reference 7.3): phi(x) = -(alpha_1 A6 + alpha_2 A7 averaged over
frames 1.. + alpha_3 A8) of the un-normalised motion (:func:`sdjax.tasks.human.objectives.motion_objective`),
alpha = 1.0 / 0.02 / 0.001, contact with true distances and the 15-degree downward-normal mask, per sample, the
gradient w.r.t. the normalised x clipped at 0.1 then scaled by lambda (2.5, the paper's; the original script
used 1.0), ``div_var``.

Metrics (reference 7.4) per case over K samples: APD per frame (averaged over frames) and std over the samples of
the (K, frames, .) tensor for translation, the other 24 parameters and ``N_MARKERS`` body vertices (zero
translation); non-collision (the paper's: fraction of scene points outside the body, per frame), its vertex-side
variant, contact at 0.02 m by true distance to the room's stored surface samples (per frame); all averaged over
frames and samples, then cases. The paper's non-collision is computed exactly but only for the scene points in
the body's bounding box (+5 cm); points outside it are outside the body (``tests/test_human_motion_exp.py`` checks
it against the all-points :func:`sdjax.tasks.human.metrics.non_collision_score`).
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
from sdjax.tasks.human.body import body_pose_dim, body_surface
from sdjax.data.scene_sdf import SceneSDF
from sdjax.tasks.human import pose as P
from sdjax.tasks.human.metrics import apd, std_over_samples
from sdjax.tasks.human.objectives import HumanGuidanceWeights, collision_loss, motion_objective, smoothness_loss

__all__ = ["MotionDataConfig", "build_motion_dataset", "load_motion_split", "rotate_motions_z", "fit_motion_bounds",
           "MotionTrainData", "make_motion_sampler", "motion_metrics", "FRAMES"]

FRAMES = 60


# ------------------------------------------------------------------------------------------------- dataset

@dataclasses.dataclass(frozen=True)
class MotionDataConfig:
    """Dataset settings (every field is part of the cache key).

    Attributes:
      n_rooms / n_test / seed / scene_points / max_splits: the rooms, as :class:`sdjax.tasks.human.pose
        .PoseDataConfig` (room k: ``default_rng([seed, k])``; its motions: generator seed ``seed * 1000 + k``).
      frames: frames per motion. candidates: refined copies per reference. steps / lr: refinement.
      n_walks / n_stands: walk and stand references tried per room.
    """

    n_rooms: int = 24
    n_test: int = 4
    seed: int = 2023
    scene_points: int = 65536
    max_splits: int = 2
    frames: int = FRAMES
    candidates: int = 3
    steps: int = 100
    lr: float = 0.01
    n_walks: int = 4
    n_stands: int = 2

    def key(self) -> str:
        return hashlib.sha1(json.dumps(dataclasses.asdict(self), sort_keys=True).encode()).hexdigest()[:10]

    def names(self) -> tuple[list[str], list[str]]:
        return P.PoseDataConfig(n_rooms=self.n_rooms, n_test=self.n_test).names()

    def gen_config(self):
        from sdjax.data.human_motion import MotionGenConfig

        return MotionGenConfig(frames=self.frames, candidates=self.candidates, steps=self.steps, lr=self.lr,
                               n_walks=self.n_walks, n_stands=self.n_stands)


def build_motion_dataset(cfg: MotionDataConfig = MotionDataConfig(), cache_dir: str | os.PathLike | None = None, *,
                         verbose: bool = False) -> Path:
    """Synthesise (or reuse, or resume) the motion dataset; returns its folder ``<cache_dir>/<cfg.key()>``."""
    from sdjax.bodies.builtin import load_builtin_body
    from sdjax.data import human_motion as hm
    from sdjax.data.indoor_scenes import generate_scene

    root = Path(cache_dir) if cache_dir else P.cache_root() / "motion_scenes"
    out = root / cfg.key()
    if (out / "meta.json").exists():
        return out
    out.mkdir(parents=True, exist_ok=True)
    train, test = cfg.names()
    body = load_builtin_body()
    gen = cfg.gen_config()
    refine, seat_refine = hm.make_motion_refiner(body, gen), hm.make_seat_refiner(body)
    stats = {}
    for k, name in enumerate(train + test):
        path = out / f"{name}.npz"
        if path.exists():  # resume an interrupted build
            stats[name] = {"motions": int(len(P._load_room(path).poses))}
            continue
        t0 = time.perf_counter()
        scene = generate_scene(np.random.default_rng([cfg.seed, k]), name=name, n_points=cfg.scene_points,
                               max_splits=cfg.max_splits)
        res = hm.generate_motions(body, scene, cfg.seed * 1000 + k, gen, refine, seat_refine)
        P._save_room(path, scene, {"poses": res["motions"], "kind": res["kind"]})
        kinds = {kd: int(np.sum(res["kind"] == kd)) for kd in hm.MOTION_KINDS}
        stats[name] = {"motions": int(len(res["motions"])), "tried": res["tried"], **kinds}
        if verbose:
            print(f"motion_scenes data: {name} ({k + 1}/{cfg.n_rooms}) {stats[name]} in "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
    meta = {"config": dataclasses.asdict(cfg), "train": train, "test": test, "rooms": stats,
            "generator": dataclasses.asdict(gen)}
    tmp = out / "meta.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2))
    os.replace(tmp, out / "meta.json")
    return out


def load_motion_split(data_dir: str | os.PathLike, split: str) -> list[P.PoseRoom]:
    """Rooms of ``split``; each room's ``poses`` are its motions (K, frames, 27) and ``kind`` their kinds."""
    return P.load_pose_split(data_dir, split)


# ------------------------------------------------------------------------------------------ representation

def rotate_motions_z(motions: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotate motions (B, T, 27) about the world z axis by theta (B,) rad; the root axis-angle stays continuous."""
    from sdjax.data.human_motion import unwrap_rotvec

    m = np.asarray(motions, np.float64)
    B, T, D = m.shape
    th = np.repeat(np.broadcast_to(np.asarray(theta, np.float64), (B,)), T)
    out = P.rotate_poses_z(m.reshape(B * T, D), th).reshape(B, T, D)
    out[:, :, 3:6] = unwrap_rotvec(out[:, :, 3:6])
    return out


def fit_motion_bounds(motions: np.ndarray, *, rotate: bool = True, n_angles: int = 16, margin: float = 0.05):
    """Bounds (27,), (27,) over all frames of motions (K, T, 27) (and their z-rotations by ``n_angles`` angles)."""
    m = np.asarray(motions, np.float64)
    if m.ndim != 3 or m.shape[2] != POSE_DIM or len(m) == 0:
        raise ValueError(f"motions: expected (K > 0, T, {POSE_DIM}), got {m.shape}")
    allm = [m]
    if rotate:
        for th in np.linspace(-np.pi, np.pi, n_angles, endpoint=False):
            allm.append(rotate_motions_z(m, np.full(len(m), th)))
    return P.fit_bounds(np.concatenate(allm).reshape(-1, POSE_DIM), rotate=False, margin=margin)


class MotionTrainData(P.PoseTrainData):
    """``batch(rng, B)`` -> {'x' (B, T, 27) normalised, 'points' (B, N, C)} (+ 'obs_values'/'obs_mask' with
    ``observation``: the first frame) float32 for :func:`sdjax.train.train`; rooms and motions rotate together
    about z with ``rotate`` (the room sampling of :class:`sdjax.tasks.human.pose.PoseTrainData`)."""

    KINDS = ("walk", "sit", "rise", "stand")
    _ITEMS = "motions"

    def __init__(self, rooms: list[P.PoseRoom], *, n_points: int, rotate: bool = True, use_color: bool = True,
                 observation: bool = False, xmin=None, xmax=None):
        super().__init__(rooms, n_points=n_points, rotate=rotate, use_color=use_color, xmin=xmin, xmax=xmax)
        self.observation = observation

    @property
    def motions(self) -> np.ndarray:
        """(M, T, 27) training motions (the base class's ``poses``)."""
        return self.poses

    @staticmethod
    def _fit_bounds(items, *, rotate):
        return fit_motion_bounds(items, rotate=rotate)

    @staticmethod
    def _rotate_z(items, theta):
        return rotate_motions_z(items, theta)

    def _to_x(self, items) -> np.ndarray:
        return P.normalize(items, self.xmin, self.xmax).astype(np.float32)

    def metadata(self) -> dict:
        return {**super().metadata(), "frames": int(self.poses.shape[1])}

    def batch(self, rng: np.random.Generator, batch_size: int) -> dict:
        out = super().batch(rng, batch_size)
        if self.observation:
            x = out["x"]
            mask = np.zeros(x.shape, bool)
            mask[:, 0] = True
            out["obs_values"] = np.where(mask, x, 0.0).astype(np.float32)
            out["obs_mask"] = mask
        return out


# ------------------------------------------------------------------------------------- guidance + sampling

def make_motion_loss(body: BuiltinBody, xmin, xmax, weights: HumanGuidanceWeights = HumanGuidanceWeights()):
    """``loss(x_norm (T, D), sdf, points (M, 3)) -> scalar`` = alpha-weighted A6 + A7 (frames 1..) + A8.

    ``body``: the built-in body (D = 27) or an :class:`~sdjax.bodies.smplx_body.SMPLXBody` (D = 79)."""
    ci = jnp.asarray(np.nonzero(np.asarray(body.contact_mask))[0])
    lo, hi = jnp.asarray(xmin, jnp.float32), jnp.asarray(xmax, jnp.float32)
    verts = jax.vmap(lambda x: body_surface(body, x))

    def loss(x, sdf, pts):
        v, n = verts(P.denormalize(x, lo, hi))
        return motion_objective(v, n, ci, sdf, pts, weights)

    return loss


def make_motion_sampler(module, schedule, body: BuiltinBody, xmin, xmax, *, frames: int = FRAMES,
                        scale: float = 2.5, clip: float = 0.1,
                        weights: HumanGuidanceWeights = HumanGuidanceWeights(), mode: str = "div_var",
                        units: str = "normalised", joint_bounds: bool = False):
    """A jitted ``sample(points (1, N, C), sdf, guide_points (M, 3), key, batch, guided, start=None) -> x``.

    x is (batch, frames, D) normalised (D = 27 built-in, 79 SMPL-X). ``start`` (D,) normalised, if given, is the
    observed first frame (inpainted at init and after every step). The room is encoded once and its tokens
    broadcast to the batch. ``mode``, ``units`` and ``joint_bounds`` as in
    :func:`sdjax.tasks.human.pose.make_room_sampler` (defaults: the paper's step).
    """
    from flax import nnx

    graphdef, state = nnx.split(module)
    loss = make_motion_loss(body, xmin, xmax, weights)
    dim = body_pose_dim(body)
    precond, box = P.guide_precondition(xmin, xmax, units), P.guide_box(dim, joint_bounds)

    def eps_fn(st, x_t, t, cond):
        return nnx.merge(graphdef, st)(x_t, t, cond["context"])

    def run(st, points, sdf, gpts, key, start, batch, guided, observed):
        ctx = nnx.merge(graphdef, st).condition(points)
        ctx = jnp.broadcast_to(ctx, (batch,) + ctx.shape[1:])
        guides = ()
        if guided:
            guides = (diffusion.Guide(lambda x, _c: -loss(x, sdf, gpts), scale=scale, mode=mode, clip=clip,
                                      clip_order="before_scale", precondition=precond, box=box),)
        obs = None
        if observed:
            obs = diffusion.Observation.from_prefix(jnp.broadcast_to(start, (batch, 1, dim)), frames)
        return diffusion.sample_ddpm(eps_fn, st, schedule, {"context": ctx}, key, (batch, frames, dim),
                                     guides=guides, obs=obs)

    jitted = jax.jit(run, static_argnames=("batch", "guided", "observed"))

    def sample(points, sdf, guide_points, key, batch: int, guided: bool, start=None):
        points = jnp.asarray(points, jnp.float32)
        if points.ndim != 3 or points.shape[0] != 1:
            raise ValueError(f"points: expected (1, N, C) for one room, got {points.shape}")
        st = jnp.zeros(dim, jnp.float32) if start is None else jnp.asarray(start, jnp.float32).reshape(dim)
        return jitted(state, points, sdf, jnp.asarray(guide_points, jnp.float32), key, st, int(batch), bool(guided),
                      start is not None)

    return sample


# ------------------------------------------------------------------------------------------------ metrics

def paper_non_collision(scene_points: np.ndarray, vertices: np.ndarray, normals: np.ndarray, *,
                        margin: float = 0.05) -> float:
    """The paper's non-collision of one body: fraction of scene points (N, 3) not inside the body (V, 3).

    Exact nearest-vertex sign test for the points in the body's bounding box (+ ``margin``); points outside it are
    counted as outside the body.
    """
    from scipy.spatial import cKDTree

    lo, hi = vertices.min(0) - margin, vertices.max(0) + margin
    sel = np.all((scene_points >= lo) & (scene_points <= hi), axis=1)
    p = scene_points[sel]
    if len(p) == 0:
        return 1.0
    d, j = cKDTree(vertices).query(p)
    inside = (np.sum((vertices[j] - p) * normals[j], -1) > 0) & (d > 0)
    return float(1.0 - inside.sum() / len(scene_points))


def _motion_fns(body: BuiltinBody, markers: np.ndarray):
    mk = jnp.asarray(markers)

    def one(x, sdf):  # x (T, 27)
        v, n = jax.vmap(lambda q: body_surface(body, q))(x)
        v0 = jax.vmap(lambda q: body_surface(body, q.at[:3].set(0.0))[0][mk])(x)
        d = jax.vmap(lambda vv: collision_loss(vv, sdf))(v[1:])
        from sdjax.data.scene_sdf import scene_sdf_query

        ncs = jnp.mean((scene_sdf_query(sdf, v) >= 0).astype(jnp.float32), -1)
        return v, n, v0, jnp.mean(d), smoothness_loss(v), ncs

    return jax.jit(jax.vmap(one, in_axes=(0, None)))


def motion_metrics(body: BuiltinBody, motions: np.ndarray, sdf: SceneSDF, eval_points: np.ndarray,
                   markers: np.ndarray | None = None, weights: HumanGuidanceWeights = HumanGuidanceWeights(),
                   tree=None, _cache: dict = {}) -> dict:  # noqa: B006 (compiled-fn cache)
    """Metrics of one case's K sampled motions (un-normalised (K, T, 27)).

    Returns:
      dict: apd_/std_ transl, params, markers (APD per frame averaged over frames; std over the samples of the
      (K, T, .) tensor); non_collision (paper, per frame); non_collision_sdf (vertex side); contact (0.02 m, true
      distance, per frame); objective_collision (A6, frames 1..), objective_contact (A7 against eval_points,
      frames 1..), objective_smoothness (A8, m^2); finite. Non-finite samples count as colliding with no contact
      and are left out of the other means.
    """
    from scipy.spatial import cKDTree

    motions = np.asarray(motions, np.float32)
    dim = body_pose_dim(body)
    if motions.ndim != 3 or motions.shape[2] != dim:
        raise ValueError(f"motions: expected (K, T, {dim}), got {motions.shape}")
    markers = P.marker_indices(body) if markers is None else np.asarray(markers)
    key = (id(body), markers.tobytes())
    if key not in _cache:
        _cache.clear()
        _cache[key] = _motion_fns(body, markers)
    K, T = motions.shape[:2]
    ok = np.all(np.isfinite(motions.reshape(K, -1)), axis=1)
    safe = np.where(ok[:, None, None], motions, 0.0).astype(np.float32)
    v, n, v0, a6, a8, ncs = (np.asarray(a) for a in _cache[key](jnp.asarray(safe), sdf))
    pts = np.asarray(eval_points, np.float64)
    tree = tree if tree is not None else cKDTree(pts)
    ci = np.nonzero(np.asarray(body.contact_mask))[0]
    d, _ = tree.query(v[:, :, ci].reshape(-1, 3))
    d = d.reshape(K, T, len(ci))
    contact = (d.min(-1) < 0.02).mean(-1)
    nz = n[:, :, ci, 2] / np.maximum(np.linalg.norm(n[:, :, ci], axis=-1), 1e-12)
    mask = (-nz > np.cos(np.deg2rad(weights.degree_threshold))).astype(np.float64)
    dist = d ** 2 if weights.squared_distance else d
    a7 = ((dist * mask).sum(-1) / (mask.sum(-1) + 1e-6))[:, 1:].mean(-1)
    nc = np.array([np.mean([paper_non_collision(pts, v[k, t], n[k, t]) for t in range(T)]) if ok[k] else 0.0
                   for k in range(K)])
    m = motions[ok]
    out = {}
    if ok.sum() >= 2:
        out.update(apd_transl=float(np.mean([apd(m[:, t, :3]) for t in range(T)])),
                   std_transl=std_over_samples(m[:, :, :3]),
                   apd_params=float(np.mean([apd(m[:, t, 3:]) for t in range(T)])),
                   std_params=std_over_samples(m[:, :, 3:]),
                   apd_markers=float(np.mean([apd(v0[ok][:, t]) for t in range(T)])),
                   std_markers=std_over_samples(v0[ok]))
    else:
        out.update(apd_transl=0.0, std_transl=0.0, apd_params=0.0, std_params=0.0, apd_markers=0.0, std_markers=0.0)
    mean_ok = lambda a: float(np.asarray(a)[ok].mean()) if ok.any() else float("nan")  # noqa: E731
    out.update(non_collision=float(np.where(ok, nc, 0.0).mean()),
               non_collision_sdf=float(np.where(ok, ncs.mean(-1), 0.0).mean()),
               contact=float(np.where(ok, contact, 0.0).mean()), objective_collision=mean_ok(a6),
               objective_contact=mean_ok(a7), objective_smoothness=mean_ok(a8),
               objective=weights.collision * mean_ok(a6) + weights.contact * mean_ok(a7)
               + weights.smoothness * mean_ok(a8), finite=float(ok.mean()))
    return out
