"""Built-in human motion data: 60-frame motions of the built-in body in procedural rooms, made by optimisation.

Kinds (all ``frames`` long at ``fps``, default 60 frames at 30 fps = 2 s):

- ``walk``: from one free floor spot near furniture to another 1.0-2.2 m away along a straight, clear path
  (0.3 m clearance from every box at shin, hip and chest height). Reference: the torso moves at constant speed
  with eased ends, faces the walking direction and bobs slightly; a procedural gait (hip flexion, knee and ankle
  angles in anti-phase between the legs, one gait cycle per 1.1 m) fades in over the first and out over the
  last 12 frames, so the motion starts and ends standing.
- ``sit``: sitting down onto a chair seat or a sofa base (the seats of :func:`sdjax.data.human_scenes
  .find_supports`). Key poses: standing 0.5 m in front of the seat facing away from it, and a seated pose optimised
  and checked by the pose generator (:mod:`sdjax.data.human_scenes`: A6 + A7 + prior, vertex non-collision >=
  0.995 and contact). Reference: standing for the first 8 frames, a smooth-step interpolation of translation and
  joint angles into the seated key pose over the next 40 (the pelvis drops late and the torso leans forward
  mid-way), then seated.
- ``rise``: a kept ``sit`` motion played backwards (standing up from the seat).
- ``stand``: standing on a free floor spot, turning in place by up to +-1.2 rad with a small torso sway.

Each reference gets ``candidates`` copies, all but the first jittered (a constant joint, yaw and translation offset
per copy, so the jitter is smooth in time; joints only for sits; walks also take a random cadence and gait
amplitude) that are refined together by Adam (a jitted ``lax.scan``, vmapped over the copies) on

    E = w_collision * A6 collision (mean over frames, scene SDF) + w_contact * contact + w_smooth * A8 smoothness
        + w_prior * ||q - q_ref||^2 (joints, mean over frames) + w_transl * ||t - t_ref||^2 + w_root * ||r - r_ref||^2
        + 10 * joint-limit violation^2,

where ``contact`` sums, per frame, the mean of the 4 smallest |SDF| over the vertices of each active support group
(the foot soles in every frame; also the gluteus and back of the thighs in seated frames), i.e. it pulls a few
vertices of each support onto the nearest surface. The SDF is the exact box-union-plus-floor field of the room,
sampled on a local ``sdf_dim``^3 grid over the motion's region (96^3 by default: 2-3 cm, so 4 cm chair legs are
seen). Defaults: w_collision 4, w_contact 1, w_smooth 300, w_prior 0.05, w_transl 0.5, w_root 0.2.

Checks (exact, after refinement): every frame keeps at least ``min_non_collision`` of its body vertices outside the
room's geometry (exact box SDF, floor included), and at least ``min_contact_frames`` of the frames have a
contact-part vertex within 0.02 m (true distance) of the room's stored surface samples (the evaluation's contact
score at the same threshold); defaults 0.98 and 0.9 (below 1 because a flat foot can miss every surface sample
in some frames). Only motions passing both (and finite) are kept.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sdjax.bodies.builtin import CONTACT_PARTS, POSE_DIM, BuiltinBody, builtin_vertices, standing_pose
from sdjax.data.scene_sdf import SceneSDF, _box_sdf, boxes_sdf_grid, scene_sdf_query
from sdjax.tasks.human.objectives import collision_loss, smoothness_loss

__all__ = ["MotionGenConfig", "MOTION_KINDS", "walk_reference", "sit_reference", "stand_reference",
           "check_motions", "exact_scene_sdf", "generate_motions", "unwrap_rotvec"]

MOTION_KINDS = ("walk", "sit", "rise", "stand")
STAND_HEIGHT = 1.282  # torso height of the rest pose with the feet on z = 0


@dataclasses.dataclass(frozen=True)
class MotionGenConfig:
    """Settings of the motion generator (metres, radians, frames)."""

    frames: int = 60
    fps: float = 30.0
    candidates: int = 3  # jittered copies per reference
    steps: int = 100
    lr: float = 0.01
    w_collision: float = 4.0
    w_contact: float = 1.0
    w_smooth: float = 300.0
    w_prior: float = 0.05
    w_transl: float = 0.5
    w_root: float = 0.2
    n_walks: int = 4  # walk references tried per room
    n_stands: int = 2
    walk_dist: tuple = (1.0, 2.2)
    clearance: float = 0.3
    jitter_joint: float = 0.06
    jitter_transl: float = 0.03
    jitter_yaw: float = 0.12
    sdf_dim: int = 96  # fine enough for chair legs (4 cm)
    margin: float = 0.8  # local SDF grid margin around the reference's xy extent, m
    min_non_collision: float = 0.98
    min_contact_frames: float = 0.9
    contact_threshold: float = 0.02
    add_rise: bool = True
    kinds: tuple = ("walk", "sit", "stand")  # reference kinds made (rise follows sit)
    seat_candidates: int = 4  # seated key-pose candidates per seat (pose generator)


def _seat_gen_config():
    from sdjax.data.human_scenes import PoseGenConfig

    return PoseGenConfig(candidates=4, steps=120, n_points=2048, min_non_collision=0.995, window=2.5, sdf_dim=96)


_SEAT_GEN = _seat_gen_config()  # the seated key poses' pose-generator settings


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _jidx(body: BuiltinBody) -> dict:
    return {n: 6 + i for i, n in enumerate(body.joint_names)}


def _support_groups(body: BuiltinBody) -> np.ndarray:
    """(2, V) bool: group 0 = foot soles (L_Leg, R_Leg), group 1 = gluteus + back of the thighs."""
    pm = np.asarray(body.part_mask)
    g0 = pm[CONTACT_PARTS.index("L_Leg")] | pm[CONTACT_PARTS.index("R_Leg")]
    g1 = pm[CONTACT_PARTS.index("gluteus")] | pm[CONTACT_PARTS.index("thighs")]
    return np.stack([g0, g1])


# -------------------------------------------------------------------------------------------- references

def walk_reference(body: BuiltinBody, start, goal, cfg: MotionGenConfig, *, speed_scale: float = 1.0,
                   amplitude: float = 1.0, floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Reference walk from ``start`` (2,) to ``goal`` (2,) floor points -> x (T, 27), active (T, 2) support flags."""
    T = cfg.frames
    j = _jidx(body)
    s = np.linspace(0.0, 1.0, T)
    # constant speed with eased ends (a smooth-step blended with the linear profile)
    prog = 0.5 * s + 0.5 * _smoothstep(s)
    a, b = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    yaw = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
    x = np.repeat(standing_pose(STAND_HEIGHT + floor_z)[None], T, 0)
    x[:, :2] = a + prog[:, None] * (b - a)
    env = _smoothstep(np.minimum(np.arange(T) / 12.0, (T - 1 - np.arange(T)) / 12.0))
    dist = float(np.linalg.norm(b - a))
    strides = speed_scale * max(1.0, dist / 1.1)  # gait cycles over the walk
    ph = 2 * np.pi * strides * prog
    amp = amplitude * env
    x[:, 2] += -0.02 * amp * (1 - np.cos(2 * ph)) / 2  # slight bob
    x[:, 5] = yaw
    for side, off in (("right", 0.0), ("left", np.pi)):
        p = ph + off
        x[:, j[f"hip_y_{side}"]] = amp * (-0.1 - 0.35 * np.sin(p))
        x[:, j[f"knee_{side}"]] = amp * (-0.15 - 0.45 * np.clip(np.sin(p - 0.6), 0, None))
        x[:, j[f"ankle_y_{side}"]] = amp * 0.15 * np.sin(p)
    active = np.zeros((T, 2), np.float32)
    active[:, 0] = 1.0
    return x, active


def sit_reference(body: BuiltinBody, seat_pose: np.ndarray, cfg: MotionGenConfig, *, stand_dist: float = 0.5,
                  floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Reference of sitting down into ``seat_pose`` (27,) (a placed seated pose) -> x (T, 27), active (T, 2)."""
    T = cfg.frames
    yaw = float(seat_pose[5])
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    st = standing_pose(STAND_HEIGHT + floor_z)
    st[3:6] = seat_pose[3:6]
    st[:2] = seat_pose[:2] + stand_dist * fwd
    t0, t1 = 8, min(T - 4, 48)
    w = _smoothstep((np.arange(T) - t0) / float(t1 - t0))[:, None]
    x = (1 - w) * st[None] + w * seat_pose[None]
    # the pelvis drops late and the torso leans forward mid-way (as people do)
    x[:, 2] = st[2] + _smoothstep((np.arange(T) - t0 - 6) / float(t1 - t0 - 6)) * (seat_pose[2] - st[2])
    j = _jidx(body)
    x[:, j["abdomen_y"]] += 0.35 * np.sin(np.pi * w[:, 0])
    active = np.zeros((T, 2), np.float32)
    active[:, 0] = 1.0
    active[t1:, 1] = 1.0
    return x, active


def stand_reference(body: BuiltinBody, spot, yaw0: float, turn: float, cfg: MotionGenConfig,
                    floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Standing on ``spot`` (2,), turning from ``yaw0`` by ``turn`` rad with a small sway -> x, active."""
    T = cfg.frames
    j = _jidx(body)
    s = np.linspace(0.0, 1.0, T)
    x = np.repeat(standing_pose(STAND_HEIGHT + floor_z)[None], T, 0)
    x[:, :2] = np.asarray(spot, np.float64)
    x[:, 5] = yaw0 + turn * _smoothstep(s)
    x[:, j["abdomen_z"]] = 0.15 * np.sin(2 * np.pi * s)
    x[:, j["abdomen_x"]] = 0.05 * np.sin(4 * np.pi * s)
    active = np.zeros((T, 2), np.float32)
    active[:, 0] = 1.0
    return x, active


# ------------------------------------------------------------------------------------------------ checks

def exact_scene_sdf(boxes, floor_z: float, p: np.ndarray) -> np.ndarray:
    """Exact signed distance (N,) of points p (N, 3) to the union of the boxes and the floor half-space, m."""
    p = np.asarray(p, np.float64)
    d = p[:, 2] - floor_z
    for b in boxes:
        d = np.minimum(d, _box_sdf(p, b.center, b.size, b.yaw))
    return d


def _clear(boxes, floor_z: float, xy: np.ndarray, clearance: float) -> bool:
    """Whether the vertical segment above each xy (K, 2) is ``clearance`` m from every box (shin, hip, chest)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    for h in (0.25, 0.9, 1.4):
        q = np.concatenate([xy, np.full((len(xy), 1), floor_z + h)], 1)
        for b in boxes:
            if np.any(_box_sdf(q, b.center, b.size, b.yaw) < clearance):
                return False
    return True


def check_motions(body: BuiltinBody, motions: np.ndarray, boxes, floor_z: float, points: np.ndarray,
                  cfg: MotionGenConfig = MotionGenConfig(), tree=None, _cache: dict = {}  # noqa: B006
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The generator's checks on motions (K, T, 27).

    Returns:
      ok (K,) bool (finite, every frame's vertex non-collision >= ``min_non_collision`` and a contact fraction of
      frames >= ``min_contact_frames``), min_nc (K,) the worst frame's fraction of vertices outside the scene, and
      contact (K,) the fraction of frames with a contact-part vertex within ``contact_threshold`` of ``points``.
    """
    from scipy.spatial import cKDTree

    motions = np.asarray(motions, np.float32)
    K, T = motions.shape[:2]
    if "verts" not in _cache:
        _cache["verts"] = jax.jit(jax.vmap(lambda x: builtin_vertices(body, x)[0]))
    fin = np.all(np.isfinite(motions.reshape(K, -1)), axis=1)
    safe = np.where(fin[:, None, None], motions, 0.0)
    v = np.asarray(_cache["verts"](jnp.asarray(safe.reshape(K * T, POSE_DIM)))).reshape(K, T, -1, 3)
    tree = tree if tree is not None else cKDTree(np.asarray(points, np.float64))
    ci = np.nonzero(np.asarray(body.contact_mask))[0]
    sd = exact_scene_sdf(boxes, floor_z, v.reshape(-1, 3)).reshape(K, T, -1)
    min_nc = (sd >= 0).mean(-1).min(-1)
    d, _ = tree.query(v[:, :, ci].reshape(-1, 3))
    contact = (d.reshape(K, T, len(ci)).min(-1) < cfg.contact_threshold).mean(-1)
    ok = fin & (min_nc >= cfg.min_non_collision) & (contact >= cfg.min_contact_frames)
    return ok, np.where(fin, min_nc, 0.0), np.where(fin, contact, 0.0)


# ------------------------------------------------------------------------------------------------ refiner

def make_motion_refiner(body: BuiltinBody, cfg: MotionGenConfig):
    """Jitted ``refine(x0 (C, T, 27), xref (C, T, 27), active (C, T, 2), sdf) -> x (C, T, 27)``."""
    groups = jnp.asarray(_support_groups(body))
    tx = optax.adam(cfg.lr)
    verts = jax.vmap(lambda x: builtin_vertices(body, x)[0])

    def energy(x, xref, active, sdf):
        v = verts(x)  # (T, V, 3)
        d = scene_sdf_query(sdf, v)  # (T, V)
        coll = jnp.mean(jax.vmap(collision_loss, in_axes=(0, None))(v, sdf))
        # the mean of the 4 smallest |sdf| of each group (a flat foot rather than one touching vertex)
        dg = -jnp.mean(jax.lax.top_k(-jnp.where(groups[None], jnp.abs(d)[:, None, :], 1e3), 4)[0], -1)  # (T, 2)
        cont = jnp.sum(active * dg) / x.shape[0]
        e = cfg.w_collision * coll + cfg.w_contact * cont + cfg.w_smooth * smoothness_loss(v)
        e = e + cfg.w_prior * jnp.mean(jnp.sum((x[:, 6:] - xref[:, 6:]) ** 2, -1))
        e = e + cfg.w_transl * jnp.mean(jnp.sum((x[:, :3] - xref[:, :3]) ** 2, -1))
        e = e + cfg.w_root * jnp.mean(jnp.sum((x[:, 3:6] - xref[:, 3:6]) ** 2, -1))
        lim = jnp.sum(jax.nn.relu(body.lower - x[:, 6:]) ** 2 + jax.nn.relu(x[:, 6:] - body.upper) ** 2)
        return e + 10.0 * lim / x.shape[0]

    def refine_one(x0, xref, active, sdf):
        def step(carry, _):
            x, s = carry
            g = jax.grad(energy)(x, xref, active, sdf)
            u, s = tx.update(g, s, x)
            return (optax.apply_updates(x, u), s), None

        (x, _), _ = jax.lax.scan(step, (x0, tx.init(x0)), None, length=cfg.steps)
        return x

    return jax.jit(jax.vmap(refine_one, in_axes=(0, 0, 0, None)))


def _local_sdf(scene, xy: np.ndarray, cfg: MotionGenConfig) -> SceneSDF:
    lo2, hi2 = xy.min(0) - cfg.margin, xy.max(0) + cfg.margin
    side = float(np.max(hi2 - lo2))  # a cube-ish grid of fixed node count
    c = 0.5 * (lo2 + hi2)
    lo = np.array([c[0] - side / 2, c[1] - side / 2, scene.floor_z - 0.2])
    hi = np.array([c[0] + side / 2, c[1] + side / 2, scene.floor_z + 2.2])
    near = [b for b in scene.boxes if np.all(np.abs(np.asarray(b.center[:2]) - c) < side / 2 + 0.5 * max(b.size))]
    return boxes_sdf_grid(near, scene.floor_z, lo, hi, cfg.sdf_dim)


def unwrap_rotvec(r: np.ndarray) -> np.ndarray:
    """Make axis-angle sequences (..., T, 3) continuous in time: each frame takes, of r_hat (theta + 2 pi k),
    k in {-1, 0, 1}, the one closest to the previous frame (the rotation is unchanged)."""
    r = np.asarray(r, np.float64).copy()
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    axis = np.where(th > 1e-9, r / np.maximum(th, 1e-12), 0.0)
    for t in range(1, r.shape[-2]):
        prev = r[..., t - 1, :]
        cands = np.stack([axis[..., t, :] * (th[..., t, :] + 2 * np.pi * k) for k in (-1, 0, 1)], -2)
        cands = np.where(th[..., t, None, :] > 1e-9, cands, r[..., t, None, :])
        best = np.argmin(np.linalg.norm(cands - prev[..., None, :], axis=-1), axis=-1)
        r[..., t, :] = np.take_along_axis(cands, best[..., None, None], -2)[..., 0, :]
    return r


# ------------------------------------------------------------------------------------------------ driver

def _free_spot(scene, rng, clearance, near_furniture=True, tries=200):
    x0, x1, y0, y1 = scene.bounds
    furn = [b for b in scene.boxes if b.label != 1]  # label 1 = wall
    for _ in range(tries):
        p = rng.uniform([x0 + 0.4, y0 + 0.4], [x1 - 0.4, y1 - 0.4])
        if not _clear(scene.boxes, scene.floor_z, p[None], clearance + 0.15):
            continue
        if near_furniture and furn:
            q = np.array([[p[0], p[1], scene.floor_z + 0.5]])
            if min(_box_sdf(q, b.center, b.size, b.yaw)[0] for b in furn) > 1.2:
                continue
        return p
    return None


def _seat_poses(body: BuiltinBody, scene, seats, rng, cfg: MotionGenConfig, pose_refine):
    """One optimised seated key pose per seat (the pose generator's refinement and checks), or None."""
    from sdjax.data import human_scenes as hs

    out = []
    for sup in seats:
        base = hs.template_pose(body, "sit", sup.yaw)
        cands = []
        for _ in range(cfg.seat_candidates):
            x = base.copy()
            x[5] += rng.normal(0, 0.1)
            x[6:] = np.clip(x[6:] + rng.normal(0, 0.05, 21), np.asarray(body.lower), np.asarray(body.upper))
            cands.append(hs._place(body, x, sup))
        sdf, pts = hs._local_scene(scene, sup.center, _SEAT_GEN)
        xs, nc, ct = (np.asarray(a) for a in pose_refine(jnp.asarray(np.stack(cands), jnp.float32), sdf,
                                                          jnp.asarray(pts)))
        ok = np.nonzero((nc >= 0.995) & (ct > 0.5) & np.all(np.isfinite(xs), axis=1))[0]
        out.append(xs[ok[np.argmax(nc[ok])]].astype(np.float64) if len(ok) else None)
    return out


def make_seat_refiner(body: BuiltinBody):
    """The pose generator's refiner (:mod:`sdjax.data.human_scenes`) used for the seated key poses."""
    from sdjax.data import human_scenes as hs

    return hs._make_refiner(body, _SEAT_GEN)


def _references(body: BuiltinBody, scene, rng: np.random.Generator, cfg: MotionGenConfig, pose_refine=None):
    """[(kind, x_ref (T, 27), active (T, 2))] of one room (walks, sits, stands)."""
    from sdjax.data import human_scenes as hs

    refs = []
    for _ in range(cfg.n_walks if "walk" in cfg.kinds else 0):
        a = _free_spot(scene, rng, cfg.clearance)
        if a is None:
            continue
        for _ in range(30):
            th, dist = rng.uniform(-np.pi, np.pi), rng.uniform(*cfg.walk_dist)
            b = a + dist * np.array([np.cos(th), np.sin(th)])
            path = a + np.linspace(0, 1, int(dist / 0.1) + 2)[:, None] * (b - a)
            if _clear(scene.boxes, scene.floor_z, path, cfg.clearance):
                x, act = walk_reference(body, a, b, cfg, floor_z=scene.floor_z)
                refs.append(("walk", x, act))
                break
    seats = [s for s in hs.find_supports(scene, rng, n_floor=0) if s.kind == "sit" and "sit" in cfg.kinds]
    if seats and pose_refine is None:
        pose_refine = make_seat_refiner(body)
    for sup, seat in zip(seats, _seat_poses(body, scene, seats, rng, cfg, pose_refine)):
        if seat is None:
            continue
        fwd = np.array([np.cos(seat[5]), np.sin(seat[5])])
        if not _clear(scene.boxes, scene.floor_z, (seat[:2] + 0.5 * fwd)[None], 0.2):
            continue
        x, act = sit_reference(body, seat, cfg, floor_z=scene.floor_z)
        refs.append(("sit", x, act))
    for _ in range(cfg.n_stands if "stand" in cfg.kinds else 0):
        p = _free_spot(scene, rng, cfg.clearance, near_furniture=False)
        if p is not None:
            x, act = stand_reference(body, p, rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2), cfg,
                                     floor_z=scene.floor_z)
            refs.append(("stand", x, act))
    return refs


def generate_motions(body: BuiltinBody, scene, seed: int, cfg: MotionGenConfig = MotionGenConfig(), refine=None,
                     pose_refine=None, *, verbose: bool = False) -> dict:
    """Refined, checked motions of the built-in body in one scene (an ``IndoorScene``-like object).

    Args:
      body: the built-in body. scene: has ``boxes``, ``floor_z``, ``bounds``, ``points``. seed: generator seed.
      cfg: settings. refine / pose_refine: shared :func:`make_motion_refiner` / :func:`make_seat_refiner`
        (built here if None).
    Returns:
      dict with ``motions (K, T, 27)`` float32 (root axis-angle unwrapped in time), ``kind (K,)`` str,
      ``min_non_collision (K,)``, ``contact (K,)`` of the kept motions, ``tried`` and ``tried_by_kind`` (refined
      candidates; a ``rise`` is a kept ``sit`` reversed, not a candidate of its own).
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    refine = refine or make_motion_refiner(body, cfg)
    tree = cKDTree(np.asarray(scene.points, np.float64))
    lo, hi = np.asarray(body.lower), np.asarray(body.upper)
    keep, kinds, keep_nc, keep_c = [], [], [], []
    tried = {k: 0 for k in MOTION_KINDS if k != "rise"}  # refined candidates (rises are reversed kept sits)
    T = cfg.frames
    for kind, xref, act in _references(body, scene, rng, cfg, pose_refine):
        x0s, refs = [], []
        for c in range(cfg.candidates):
            x = xref.copy()
            r = xref.copy()
            if kind == "walk" and c > 0:  # another cadence and gait amplitude
                a, b = xref[0, :2], xref[-1, :2]
                r, _ = walk_reference(body, a, b, cfg, speed_scale=rng.uniform(0.85, 1.15),
                                      amplitude=rng.uniform(0.7, 1.2), floor_z=scene.floor_z)
                x = r.copy()
            if c > 0 or kind == "walk":  # copy 0 starts at the reference (walks differ by cadence instead)
                x[:, 6:] = np.clip(x[:, 6:] + rng.normal(0, cfg.jitter_joint, 21), lo, hi)
                if kind != "sit":  # the seated key pose is already optimised and checked in place
                    x[:, 5] += rng.normal(0, cfg.jitter_yaw)
                    x[:, :2] += rng.normal(0, cfg.jitter_transl, 2)
            x0s.append(x)
            refs.append(r)
        sdf = _local_sdf(scene, xref[:, :2], cfg)
        xs = np.asarray(refine(jnp.asarray(np.stack(x0s), jnp.float32), jnp.asarray(np.stack(refs), jnp.float32),
                               jnp.asarray(np.repeat(act[None], cfg.candidates, 0)), sdf))
        ok, mnc, ct = check_motions(body, xs, scene.boxes, scene.floor_z, scene.points, cfg, tree=tree)
        tried[kind] += len(xs)
        if verbose:
            print(f"  {kind}: kept {int(ok.sum())}/{len(xs)} min_nc {np.round(mnc, 3)} contact {np.round(ct, 2)}")
        for i in np.nonzero(ok)[0]:
            xi = xs[i].astype(np.float64)
            xi[:, 3:6] = unwrap_rotvec(xi[:, 3:6])
            keep.append(xi)
            kinds.append(kind)
            keep_nc.append(mnc[i])
            keep_c.append(ct[i])
            if kind == "sit" and cfg.add_rise:  # time reversal: standing up (same frames, same checks)
                keep.append(xi[::-1].copy())
                kinds.append("rise")
                keep_nc.append(mnc[i])
                keep_c.append(ct[i])
    motions = np.stack(keep).astype(np.float32) if keep else np.zeros((0, T, POSE_DIM), np.float32)
    return dict(motions=motions, kind=np.asarray(kinds, dtype="U5"), min_non_collision=np.asarray(keep_nc),
                contact=np.asarray(keep_c), tried=int(sum(tried.values())), tried_by_kind=tried)
