"""FK2Plan-style Franka trajectory data: planning problems, OMPL RRT-Connect, post-processing, files, loader.

Pipeline per scene (:func:`generate_scene_trajectories`):
  1. Pose pairs. End-effector poses are drawn above the table (x 0.3-0.8, y -0.45-0.45, z 0.05-0.45 m; tool
     pointing down within 0.35 rad, any yaw) and solved by damped least-squares IK (several seeds each); a pose is
     kept if IK converges (1 mm, 0.01 rad) and the configuration has >= ``margin`` clearance to the scene (sphere
     model). Start/goal pairs are drawn from the kept configurations with joint distance >= ``min_joint_dist``.
  2. Planning. OMPL RRT-Connect in the 7-D joint box (Franka limits), states valid iff the sphere model clears the
     scene by ``margin``; edges checked at OMPL's resolution (``check_resolution`` of the space extent).
  3. Post-processing. OMPL's simplifier (shortcutting + B-spline smoothing), our own random shortcutting, then a
     trapezoidal velocity profile along the arc length (``v_max`` rad/s, ``a_max`` rad/s^2, L2 in joint space)
     sampled every ``dt`` s: consecutive frames differ by at most ``v_max * dt`` rad.
  4. Validation. Every trajectory is re-checked densely (segments subdivided to <= ``validate_step`` rad) with
     clearance >= 0; invalid ones are dropped (counted in the info).

Files (the FK2Plan layout of SceneDiffuser's ``datasets/fk2plan.py``), under ``out_dir``:
  * ``scene_pcds_nors.pkl``: {scene_id: (N, 6) float32 xyz + normal};
  * ``fk2plan_dataset.pkl``: {'info': dict, 'metadata': [(scene_id, start_goal_pose, tra_qpos (T_i, 7))]} with
    ``start_goal_pose`` = (2, 7) [xyz, quat wxyz] of the end effector at start and goal;
  * ``scene_primitives.pkl`` (sdjax addition): {scene_id: TabletopScene.to_dict()} for simulation;
  * ``desc.json``; ``parts/<scene_id>.pkl`` per-scene results (resumability).
Scene ids are ``dthvl15jruz9i2fok6bsy3qamp8c4nex`` + 3 digits, as in the original; by default scenes 000-159 are
train and 160-199 test.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.data import tabletop as tt
from sdjax.robots import franka

SCENE_PREFIX = "dthvl15jruz9i2fok6bsy3qamp8c4nex"


PRESET_NAMES = ("default", "small", "tiny", "device")


def scene_id(i: int) -> str:
    return f"{SCENE_PREFIX}{i:03d}"


@dataclasses.dataclass(frozen=True)
class GenConfig:
    """Trajectory-generation settings. ``preset('small')`` is a CPU-sized variant."""

    n_scenes: int = 200
    n_train_scenes: int = 160
    traj_per_scene: int = 99  # 200 x 99 = 19,800
    seed: int = 0
    n_points: int = 4096
    margin: float = 0.01  # m, planning clearance
    min_joint_dist: float = 1.0  # rad, start-goal L2 distance
    plan_time: float = 2.0  # s per RRT-Connect query
    check_resolution: float = 0.002  # fraction of the state-space extent per edge check
    v_max: float = 1.0  # rad/s (L2)
    a_max: float = 2.0  # rad/s^2
    dt: float = 1.0 / 30.0  # s between stored frames
    validate_step: float = 0.005  # rad
    min_frames: int = 66  # FK2Plan needs len > 64 to make a 65-frame window
    n_pose_candidates: int = 512
    test_traj_per_scene: int = -1  # trajectories planned in test scenes (-1: as traj_per_scene)
    test_problems: int = 0  # extra start/goal problems per test scene (no trajectory), for evaluation

    @staticmethod
    def preset(name: str) -> "GenConfig":
        if name == "default":
            return GenConfig()
        if name == "small":
            return GenConfig(n_scenes=10, n_train_scenes=8, traj_per_scene=16, plan_time=1.0)
        if name == "tiny":
            return GenConfig(n_scenes=2, n_train_scenes=1, traj_per_scene=3, plan_time=1.0, n_pose_candidates=128)
        if name == "device":  # one GPU-host call: 40 unseen scenes x 64 problems, as many train scenes as time allows
            return GenConfig(n_scenes=200, n_train_scenes=160, traj_per_scene=8, plan_time=1.0,
                             test_traj_per_scene=0, test_problems=64)
        raise ValueError(f"unknown preset {name!r}; expected one of {PRESET_NAMES}")


# ----------------------------------------------------------------------------------------------------------------
# Collision model.


_CLEARANCE_FNS: dict = {}


def make_clearance_fn(model: franka.FrankaModel):
    """Jitted ``clearance(geoms, q (N, 7)) -> (N,)``: min sphere-to-scene clearance (m), link0 excluded.

    One function per model object (cached), so its compiled programs (one per batch size) are reused across
    scenes in a process instead of recompiling for every scene.
    """
    hit = _CLEARANCE_FNS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    fn = _make_clearance_fn(model)
    _CLEARANCE_FNS[id(model)] = (model, fn)
    return fn


def _make_clearance_fn(model: franka.FrankaModel):
    mask = jnp.asarray(np.asarray(model.sphere_link) > 0)
    radii = jnp.asarray(model.sphere_radius, jnp.float32)

    @jax.jit
    def clearance(geoms, q):
        def one(qq):
            c = franka.sphere_centers(model, qq)
            return jnp.min(jnp.where(mask, tt.sphere_clearance(geoms, c, radii), jnp.inf))

        return jax.vmap(one)(q)

    return clearance


def densify(path: np.ndarray, max_step: float) -> np.ndarray:
    """Subdivide a joint path (T, 7) so no segment is longer than ``max_step`` rad (L2)."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / max_step)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def path_is_valid(clearance, geoms, path: np.ndarray, step: float, min_clearance: float = 0.0) -> bool:
    """True iff the densely subdivided path has clearance >= ``min_clearance`` everywhere."""
    dense = densify(np.asarray(path, np.float32), step)
    n = len(dense)
    pad = int(2 ** np.ceil(np.log2(max(n, 8))))  # bucket sizes to limit recompiles
    q = np.concatenate([dense, np.repeat(dense[-1:], pad - n, 0)])
    return bool(np.asarray(clearance(geoms, jnp.asarray(q))).min() >= min_clearance)


# ----------------------------------------------------------------------------------------------------------------
# Problems.


def _rot_down(yaw, tilt_axis, tilt):
    """Tool z pointing down (-z world), rotated by yaw about world z and tilted by ``tilt`` about an xy axis."""
    Rx = np.diag([1.0, -1.0, -1.0])  # rotation by pi about x: tool z -> -world z
    cz, sz = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ax = np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0.0])
    K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    Rt = np.eye(3) + np.sin(tilt) * K + (1 - np.cos(tilt)) * K @ K
    return Rt @ Rz @ Rx


def sample_valid_configs(model, clearance, geoms, n: int, rng: np.random.Generator, margin: float, seeds: int = 4):
    """Collision-free IK solutions for random end-effector poses above the table.

    Returns:
      q: (M, 7) configurations (M <= n), pose: (M, 7) [xyz, quat wxyz] of their end-effector poses.
    """
    import mujoco

    pos = np.stack([rng.uniform(0.3, 0.8, n), rng.uniform(-0.45, 0.45, n), rng.uniform(0.05, 0.45, n)], 1)
    R = np.stack(
        [_rot_down(rng.uniform(-np.pi, np.pi), rng.uniform(0, 2 * np.pi), rng.uniform(0, 0.35)) for _ in range(n)]
    )
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    P = np.repeat(pos, seeds, 0).astype(np.float32)
    RR = np.repeat(R, seeds, 0).astype(np.float32)
    q0 = np.clip(franka.Q_READY + rng.normal(0, 0.6, (n * seeds, 7)), lo, hi).astype(np.float32)
    q, pe, re_ = franka.solve_ik(model, jnp.asarray(q0), jnp.asarray(P), jnp.asarray(RR), iters=120)
    q, pe, re_ = np.asarray(q), np.asarray(pe), np.asarray(re_)
    ok = (pe < 1e-3) & (re_ < 1e-2) & (np.asarray(clearance(geoms, jnp.asarray(q))) >= margin)
    ok &= np.all((q > lo + 1e-3) & (q < hi - 1e-3), axis=1)
    ok = ok.reshape(n, seeds)
    first = np.argmax(ok, axis=1)
    keep = ok.any(1)
    idx = np.nonzero(keep)[0] * seeds + first[keep]
    quat = np.zeros((len(idx), 4))
    for j, i in enumerate(idx):
        mujoco.mju_mat2Quat(quat[j], RR[i].astype(np.float64).reshape(-1))
    return q[idx], np.concatenate([P[idx], quat], 1)


# ----------------------------------------------------------------------------------------------------------------
# Planning and post-processing.


_OMPL_SEEDED = False


def plan_rrt_connect(
    is_valid, q_start, q_goal, lower, upper, *, time_limit: float, resolution: float, seed: int, simplify: bool = True
):
    """OMPL RRT-Connect in the joint box; returns the (simplified) waypoint path (W, 7) or None, and the time (s).

    OMPL's global RNG is seeded from ``seed`` on the first call in a process only (OMPL refuses later seeds), so
    scenes and start/goal pairs are deterministic but the exact RRT paths depend on the order of queries.
    Start and goal are checked before the clock starts (this also compiles a jitted ``is_valid``, whose first call
    would otherwise eat the time limit); an invalid one returns (None, 0.0).
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    global _OMPL_SEEDED
    q_start, q_goal = np.asarray(q_start, np.float32), np.asarray(q_goal, np.float32)
    if not (bool(is_valid(q_start)) and bool(is_valid(q_goal))):
        return None, 0.0
    if not _OMPL_SEEDED:  # OMPL's RNG can be seeded once per process, before its first use
        ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
        _OMPL_SEEDED = True
    space = ob.RealVectorStateSpace(7)
    b = ob.RealVectorBounds(7)
    for i in range(7):
        b.setLow(i, float(lower[i]))
        b.setHigh(i, float(upper[i]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(is_valid(np.array([s[i] for i in range(7)], np.float32))))
    ss.getSpaceInformation().setStateValidityCheckingResolution(resolution)
    st, gl = space.allocState(), space.allocState()
    for i in range(7):
        st[i], gl[i] = float(q_start[i]), float(q_goal[i])
    ss.setStartAndGoalStates(st, gl)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    t0 = time.perf_counter()
    solved = ss.solve(time_limit)
    if not (solved and ss.haveExactSolutionPath()):
        return None, time.perf_counter() - t0
    if simplify:
        ss.simplifySolution()
    dt = time.perf_counter() - t0
    p = ss.getSolutionPath()
    return np.array([[p.getState(k)[i] for i in range(7)] for k in range(p.getStateCount())], np.float32), dt


def shortcut(path: np.ndarray, valid_segment, rng: np.random.Generator, tries: int = 50) -> np.ndarray:
    """Random shortcutting: replace the sub-path between two random waypoints by a straight segment if valid."""
    path = np.asarray(path)
    for _ in range(tries):
        if len(path) < 3:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i < 2:
            continue
        if valid_segment(path[i], path[j]):
            path = np.concatenate([path[: i + 1], path[j:]])
    return path


def time_parametrize(path: np.ndarray, v_max: float, a_max: float, dt: float) -> np.ndarray:
    """Resample a waypoint path (W, 7) with a trapezoidal speed profile along its L2 arc length.

    Returns (T, 7) frames at times 0, dt, ..., t_end (last frame = goal); speed <= v_max, |accel| <= a_max.
    """
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_cum = np.concatenate([[0.0], np.cumsum(seg)])
    L = s_cum[-1]
    if L <= 0:
        return path[:1].copy()
    t_acc = v_max / a_max
    if a_max * t_acc**2 >= L:  # triangular profile
        t_acc = np.sqrt(L / a_max)
        v_peak, t_flat = a_max * t_acc, 0.0
    else:
        v_peak, t_flat = v_max, (L - a_max * t_acc**2) / v_max
    T = 2 * t_acc + t_flat
    t = np.arange(0.0, T, dt)
    t = np.append(t, T) if T - t[-1] > 1e-9 else t
    s = np.where(
        t < t_acc,
        0.5 * a_max * t**2,
        np.where(
            t < t_acc + t_flat,
            0.5 * a_max * t_acc**2 + v_peak * (t - t_acc),
            L - 0.5 * a_max * np.maximum(T - t, 0.0) ** 2,
        ),
    )
    s = np.clip(s, 0.0, L)
    out = np.stack([np.interp(s, s_cum, path[:, d]) for d in range(path.shape[1])], 1)
    out[-1] = path[-1]
    return out.astype(np.float32)


def sample_problems(qs: np.ndarray, n: int, rng: np.random.Generator, min_joint_dist: float) -> np.ndarray:
    """Up to ``n`` start/goal pairs (P, 2, 7) from collision-free configurations ``qs`` (M, 7), L2 >= min_joint_dist.

    Pairs are distinct draws without replacement of (i, j), i != j; fewer than ``n`` come back when the
    configurations admit fewer far-enough pairs.
    """
    m = len(qs)
    if m < 2 or n <= 0:
        return np.zeros((0, 2, 7), np.float32)
    d = np.linalg.norm(qs[:, None] - qs[None], axis=-1)
    i, j = np.nonzero((d >= min_joint_dist) & ~np.eye(m, dtype=bool))
    if len(i) == 0:
        return np.zeros((0, 2, 7), np.float32)
    pick = rng.permutation(len(i))[:n]
    return np.stack([qs[i[pick]], qs[j[pick]]], 1).astype(np.float32)


def generate_scene_trajectories(index: int, cfg: GenConfig, model: franka.FrankaModel | None = None) -> dict:
    """Scene ``index``: scene, point cloud, up to ``cfg.traj_per_scene`` validated trajectories (test scenes:
    ``cfg.test_traj_per_scene`` if >= 0) and, for test scenes, ``cfg.test_problems`` unplanned start/goal pairs."""
    model = franka.load_franka() if model is None else model
    clearance = make_clearance_fn(model)
    scene = tt.generate_scene(cfg.seed * 100003 + index)
    geoms = {k: jnp.asarray(v) for k, v in tt.scene_arrays(scene).items()}
    rng = np.random.default_rng([cfg.seed, index])
    pc = tt.scene_point_cloud(scene, cfg.n_points, seed=int(rng.integers(1 << 31)))
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)

    def is_valid(q):
        return clearance(geoms, q[None])[0] >= cfg.margin

    def valid_segment(a, b):
        return path_is_valid(clearance, geoms, np.stack([a, b]), cfg.validate_step, cfg.margin)

    qs, poses = sample_valid_configs(model, clearance, geoms, cfg.n_pose_candidates, rng, cfg.margin)
    trajs, stats = [], {"attempts": 0, "plan_fail": 0, "invalid": 0, "short": 0, "plan_s": []}
    is_test = index >= cfg.n_train_scenes
    n_traj = cfg.traj_per_scene if not is_test or cfg.test_traj_per_scene < 0 else cfg.test_traj_per_scene
    problems = sample_problems(qs, cfg.test_problems if is_test else 0, rng, cfg.min_joint_dist)
    if len(qs) < 2:
        return {"scene": scene.to_dict(), "pcd": pc, "trajs": trajs, "stats": stats, "problems": problems}
    while len(trajs) < n_traj and stats["attempts"] < 4 * n_traj:
        stats["attempts"] += 1
        i, j = rng.choice(len(qs), 2, replace=False)
        if np.linalg.norm(qs[i] - qs[j]) < cfg.min_joint_dist:
            continue
        path, t_plan = plan_rrt_connect(
            is_valid, qs[i], qs[j], lo, hi, time_limit=cfg.plan_time, resolution=cfg.check_resolution,
            seed=int(rng.integers(1 << 30)),
        )
        stats["plan_s"].append(t_plan)
        if path is None:
            stats["plan_fail"] += 1
            continue
        path = shortcut(path, valid_segment, rng)
        tra = time_parametrize(path, cfg.v_max, cfg.a_max, cfg.dt)
        if len(tra) < cfg.min_frames:
            stats["short"] += 1
            continue
        if not path_is_valid(clearance, geoms, tra, cfg.validate_step, 0.0):
            stats["invalid"] += 1
            continue
        trajs.append((np.stack([poses[i], poses[j]]).astype(np.float32), tra))
    return {"scene": scene.to_dict(), "pcd": pc, "trajs": trajs, "stats": stats, "problems": problems}


def _worker(args):
    index, cfg, out_dir = args
    part = Path(out_dir) / "parts" / f"{scene_id(index)}.pkl"
    if part.exists():
        return index
    res = generate_scene_trajectories(index, cfg)
    tmp = part.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(res, f)
    os.replace(tmp, part)
    return index


def generate_dataset(
    out_dir: str | Path, cfg: GenConfig, *, workers: int = 2, progress: bool = True, time_limit_s: float = 0.0,
    test_only: bool = False,
) -> dict:
    """Generate (or resume) the whole dataset in ``out_dir`` in parallel, then write the FK2Plan files.

    Finished scenes are kept in ``parts/``; re-running skips them. Test scenes are generated first. With
    ``time_limit_s`` > 0 no scene is started after that budget, workers still running are stopped, and the files
    are written from the finished scenes (``info["missing_scenes"]`` lists the others). ``test_only`` generates
    the test scenes alone (an evaluation set for a model trained elsewhere; a later run without it adds the
    training scenes). Returns the ``info`` dict.
    """
    out = Path(out_dir)
    (out / "parts").mkdir(parents=True, exist_ok=True)
    order = list(range(cfg.n_train_scenes, cfg.n_scenes)) + ([] if test_only else list(range(cfg.n_train_scenes)))
    todo = [(i, cfg, str(out)) for i in order if not (out / "parts" / f"{scene_id(i)}.pkl").exists()]
    t0 = time.perf_counter()
    if todo:
        from tqdm import tqdm

        bar = tqdm(total=cfg.n_scenes, initial=cfg.n_scenes - len(todo), disable=not progress, desc="scenes")
        if workers <= 1:
            for a in todo:
                if time_limit_s > 0 and time.perf_counter() - t0 > time_limit_s:
                    break
                _worker(a)
                bar.update(1)
        else:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(workers) as pool:
                it = pool.imap_unordered(_worker, todo)
                for _ in range(len(todo)):
                    left = time_limit_s - (time.perf_counter() - t0) if time_limit_s > 0 else None
                    if left is not None and left <= 0:
                        pool.terminate()
                        break
                    try:
                        it.next(timeout=left)
                    except mp.TimeoutError:
                        pool.terminate()
                        break
                    bar.update(1)
        bar.close()
    return write_fk2plan(out, cfg)


def write_fk2plan(out: Path, cfg: GenConfig) -> dict:
    """Merge ``parts/`` into ``scene_pcds_nors.pkl``, ``fk2plan_dataset.pkl``, ``scene_primitives.pkl`` and, when
    test problems were drawn, ``test_problems.pkl`` ({scene_id: (P, 2, 7) start/goal joints}). Scenes without a
    part file are skipped and listed in ``info["missing_scenes"]``."""
    out = Path(out)
    pcds, meta, prims, plan_s, problems, missing = {}, [], {}, [], {}, []
    totals = {"attempts": 0, "plan_fail": 0, "invalid": 0, "short": 0}
    for i in range(cfg.n_scenes):
        sid = scene_id(i)
        part = out / "parts" / f"{sid}.pkl"
        if not part.is_file():
            missing.append(sid)
            continue
        with open(part, "rb") as f:
            r = pickle.load(f)
        pcds[sid] = r["pcd"]
        prims[sid] = r["scene"]
        if len(r.get("problems", ())):
            problems[sid] = np.asarray(r["problems"], np.float32)
        meta += [(sid, sg, tra) for sg, tra in r["trajs"]]
        for k in totals:
            totals[k] += r["stats"][k]
        plan_s += list(r["stats"]["plan_s"])
    info = {
        "n_scenes": cfg.n_scenes,
        "train_scenes": [scene_id(i) for i in range(cfg.n_train_scenes) if scene_id(i) in pcds],
        "test_scenes": [scene_id(i) for i in range(cfg.n_train_scenes, cfg.n_scenes) if scene_id(i) in pcds],
        "missing_scenes": missing,
        "n_trajectories": len(meta),
        "n_test_problems": int(sum(len(v) for v in problems.values())),
        "config": dataclasses.asdict(cfg),
        "mean_plan_s": float(np.mean(plan_s)) if plan_s else float("nan"),
        **totals,
    }
    for name, obj in [
        ("scene_pcds_nors.pkl", pcds),
        ("fk2plan_dataset.pkl", {"info": info, "metadata": meta}),
        ("scene_primitives.pkl", prims),
    ] + ([("test_problems.pkl", problems)] if problems else []):
        with open(out / (name + ".tmp"), "wb") as f:
            pickle.dump(obj, f)
        os.replace(out / (name + ".tmp"), out / name)
    (out / "desc.json").write_text(json.dumps({k: v for k, v in info.items() if k != "config"}, indent=1))
    return info


# ----------------------------------------------------------------------------------------------------------------
# OMPL baseline on given problems.


def _solve_chunk(args):
    scenes, q0, qg, time_limit, resolution, seed = args
    model = franka.load_franka()
    clearance = make_clearance_fn(model)
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    ok, plan_s = [], []
    for k, (sc, a, b) in enumerate(zip(scenes, q0, qg)):
        g = {n: jnp.asarray(v) for n, v in tt.scene_arrays(tt.TabletopScene.from_dict(sc)).items()}
        path, t = plan_rrt_connect(
            lambda q, g=g: clearance(g, q[None])[0] >= 0.0, a, b, lo, hi, time_limit=time_limit,
            resolution=resolution, seed=seed + k, simplify=False,
        )
        ok.append(path is not None)
        plan_s.append(t)
    return np.asarray(ok, bool), np.asarray(plan_s, np.float64)


def solve_problems(
    scenes: list, q0: np.ndarray, q_goal: np.ndarray, *, time_limit: float = 2.0, resolution: float = 0.002,
    workers: int = 1, seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """The OMPL baseline: RRT-Connect (no simplification) on each problem, valid iff clearance >= 0 (sphere model).

    Args:
      scenes: C ``TabletopScene`` objects (or their ``to_dict()``), one per problem.
      q0, q_goal: (C, 7) start and goal joints (rad).
      time_limit: s per query; resolution: OMPL edge-check resolution (fraction of the space extent).
      workers: > 1 splits the problems over that many spawned processes (each compiles the clearance once).
    Returns:
      ok (C,) bool (an exact solution was found) and plan_s (C,) wall seconds of each query.
    """
    q0, q_goal = np.asarray(q0, np.float32), np.asarray(q_goal, np.float32)
    if q0.shape != q_goal.shape or q0.ndim != 2 or q0.shape[1] != 7 or len(scenes) != len(q0):
        raise ValueError(f"solve_problems: expected C scenes and (C, 7) q0/q_goal, got {len(scenes)}, {q0.shape}, "
                         f"{q_goal.shape}")
    sc = [s.to_dict() if isinstance(s, tt.TabletopScene) else s for s in scenes]
    n = len(sc)
    if n == 0:
        return np.zeros(0, bool), np.zeros(0)
    workers = max(1, min(int(workers), n))
    bounds = np.linspace(0, n, workers + 1).astype(int)
    chunks = [(sc[a:b], q0[a:b], q_goal[a:b], time_limit, resolution, seed + a) for a, b in zip(bounds[:-1], bounds[1:])]
    if workers == 1:
        res = [_solve_chunk(c) for c in chunks]
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            res = pool.map(_solve_chunk, chunks)
    return np.concatenate([r[0] for r in res]), np.concatenate([r[1] for r in res])


# ----------------------------------------------------------------------------------------------------------------
# Loader (also reads the original FK2Plan files).


@dataclasses.dataclass(frozen=True)
class FK2PlanData:
    """Loaded FK2Plan data (host NumPy).

    Attributes:
      scene_ids: sorted scene ids present in the trajectory file.
      pcds: {scene_id: (N, 6) float32}.
      trajs: list of (scene_id, tra_qpos (T_i, 7) float32).
      start_goal: list of the carried ``start_goal_pose`` objects (unused by training, as in the original).
      primitives: {scene_id: TabletopScene} if ``scene_primitives.pkl`` exists (sdjax data), else {}.
      problems: {scene_id: (P, 2, 7) start/goal joints} from ``test_problems.pkl`` (sdjax data), else {}.
      info: the trajectory pickle's ``info`` dict (sdjax data lists ``train_scenes``/``test_scenes``), else {}.
    """

    scene_ids: list
    pcds: dict
    trajs: list
    start_goal: list
    primitives: dict
    problems: dict = dataclasses.field(default_factory=dict)
    info: dict = dataclasses.field(default_factory=dict)

    def split(self, n_train_scenes: int = 160) -> tuple[list, list]:
        """Train/test scene ids. By index (original: 000-159 train, 160-199 test), unless ``info`` lists the
        generator's ``train_scenes``/``test_scenes`` (so a partly generated dataset keeps its split); then the
        first ``n_train_scenes`` listed train scenes and all listed test scenes."""
        ids = sorted(self.pcds)
        if "train_scenes" in self.info and "test_scenes" in self.info:
            tr, te = set(self.info["train_scenes"]), set(self.info["test_scenes"])
            return [s for s in ids if s in tr][:n_train_scenes], [s for s in ids if s in te]
        return ids[:n_train_scenes], ids[n_train_scenes:]


def load_fk2plan(data_dir: str | Path, traj_file: str = "fk2plan_dataset.pkl") -> FK2PlanData:
    """Read ``scene_pcds_nors.pkl`` + the trajectory pickle (original FK2Plan files or sdjax-generated ones).

    Raises:
      FileNotFoundError: a file is missing; ValueError: a trajectory is not (T, 7) or a scene lacks a cloud.
    """
    d = Path(data_dir)
    for name in ("scene_pcds_nors.pkl", traj_file):
        if not (d / name).is_file():
            raise FileNotFoundError(f"{d / name} not found; expected the FK2Plan layout (see sdjax.data.fk2plan)")
    with open(d / "scene_pcds_nors.pkl", "rb") as f:
        pcds = {k: np.asarray(v, np.float32) for k, v in pickle.load(f).items()}
    with open(d / traj_file, "rb") as f:
        raw = pickle.load(f)
    meta = raw["metadata"] if isinstance(raw, dict) else raw
    info = dict(raw.get("info", {})) if isinstance(raw, dict) and isinstance(raw.get("info"), dict) else {}
    trajs, sg = [], []
    for k, item in enumerate(meta):
        sid, pose, tra = item[0], item[1], np.asarray(item[2], np.float32)
        if tra.ndim != 2 or tra.shape[1] != 7:
            raise ValueError(f"trajectory {k} of scene {sid}: expected (T, 7) joint angles, got {tra.shape}")
        if sid not in pcds:
            raise ValueError(f"trajectory {k}: scene {sid!r} has no point cloud in scene_pcds_nors.pkl")
        trajs.append((sid, tra))
        sg.append(pose)
    prims = {}
    if (d / "scene_primitives.pkl").is_file():
        with open(d / "scene_primitives.pkl", "rb") as f:
            prims = {k: tt.TabletopScene.from_dict(v) for k, v in pickle.load(f).items()}
    problems = {}
    if (d / "test_problems.pkl").is_file():
        with open(d / "test_problems.pkl", "rb") as f:
            problems = {k: np.asarray(v, np.float32) for k, v in pickle.load(f).items()}
        for k, v in problems.items():
            if v.ndim != 3 or v.shape[1:] != (2, 7):
                raise ValueError(f"test_problems.pkl scene {k}: expected (P, 2, 7) start/goal joints, got {v.shape}")
    return FK2PlanData(sorted({s for s, _ in trajs}), pcds, trajs, sg, prims, problems, info)


def main(argv=None):
    import argparse

    p = argparse.ArgumentParser(description="Generate FK2Plan-style Franka trajectories with OMPL RRT-Connect")
    p.add_argument("--out", required=True)
    p.add_argument("--preset", default="small", choices=list(PRESET_NAMES))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit-s", type=float, default=0.0, help="stop starting scenes after this budget (0 off)")
    p.add_argument("--test-only", action="store_true",
                   help="generate only the test scenes (with their --test-problems), e.g. to evaluate a checkpoint "
                        "trained on other data; rerunning without it adds the training scenes")
    for f in ("n_scenes", "n_train_scenes", "traj_per_scene", "test_traj_per_scene", "test_problems",
              "n_pose_candidates"):
        p.add_argument("--" + f.replace("_", "-"), dest=f, type=int, default=None, help="override the preset's value")
    p.add_argument("--plan-time", dest="plan_time", type=float, default=None, help="override the preset's value")
    a = p.parse_args(argv)
    over = {k: getattr(a, k) for k in ("n_scenes", "n_train_scenes", "traj_per_scene", "test_traj_per_scene",
                                        "test_problems", "n_pose_candidates", "plan_time") if getattr(a, k) is not None}
    cfg = dataclasses.replace(GenConfig.preset(a.preset), seed=a.seed, **over)
    info = generate_dataset(a.out, cfg, workers=a.workers, time_limit_s=a.time_limit_s, test_only=a.test_only)
    summary = {k: v for k, v in info.items() if k not in ("config", "train_scenes", "test_scenes", "missing_scenes")}
    summary.update(train_scenes=len(info["train_scenes"]), test_scenes=len(info["test_scenes"]),
                   missing_scenes=len(info["missing_scenes"]))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
