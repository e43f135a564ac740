"""arm_franka: Franka motion planning in cluttered tabletop scenes (SceneDiffuser's FK2Plan task).

Data: ``python -m sdjax.data.fk2plan --out runs/fk2plan --preset default`` (200 scenes, ~19.8k OMPL
trajectories; ``--preset small`` for CPU). Model: 65-frame windows of 7-D normalised joints, T = 30, L1 loss,
position embedding, frame-0 inpainting, PointTransformer (from scratch, 16 tokens for 4096 points).
Evaluation: closed-loop MJX execution on the unseen scenes (one world per case, its own scene), A11 guidance
lambda 0.2 in the stable form, plus the OMPL RRT-Connect baseline on the same problems.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.config import DiffusionConfig, ExperimentConfig, ModelConfig, TrainConfig


@dataclasses.dataclass(frozen=True)
class ArmData:
    data_dir: str = "runs/fk2plan"
    n_train_scenes: int = 160
    n_points: int = 4096


CONFIG = ExperimentConfig(
    name="arm_franka",
    task="arm",
    # T = 30 and L1 as the original, but a cosine schedule: the original's linear betas 1e-4..1e-2 end at
    # abar_T = 0.859, so sampling from N(0, I) starts far off anything the net saw in training (reference 2.1) and
    # the plans came out as noise (measured: frame 10 moved 2.7 rad from frame 0 vs 0.27 rad in the data).
    # The original: --diffusion.schedule linear.
    diffusion=DiffusionConfig(steps=30, schedule="cosine", beta_start=1e-4, beta_end=1e-2, loss="l1"),
    model=ModelConfig(d_x=7, horizon=65, encoder="pointtransformer", use_position_embedding=True, c_in=3,
                      n_points=4096, d_model=512, nblocks=4, dropout=0.1),  # the original: transformer dropout 0.1
    train=TrainConfig(steps=20000, batch_size=128, lr=1e-4),
    data=ArmData(),
)

PRESETS = {
    # CPU run: 8 training scenes, a narrow eps-net and a PointNet encoder (16 tokens); the PointTransformer of the
    # default config takes ~2.4 s per batch of 16 on the shared 2-core CPU (measured), PointNet ~0.4 s.
    "small": {"data.data_dir": "runs/fk2plan_small", "data.n_train_scenes": 8, "train.steps": 100000,
              "train.batch_size": 16, "train.lr": 3e-4, "model.encoder": "pointnet", "model.num_tokens": 16,
              "model.encoder_width": 0.25, "model.d_model": 128, "model.nblocks": 2, "model.num_heads": 4,
              "model.dim_head": 32, "model.dropout": 0.0, "train.log_every": 25, "train.ckpt_every": 250},
    # one H100 call (evals/device/arm_h100.sh): data generated there in minutes, training for a wall-clock budget;
    # the PointTransformer encoder (16 tokens for 4096 points) at half width and a 256-wide eps-net.
    "device": {"data.data_dir": "runs/fk2plan_dev", "data.n_train_scenes": 160, "train.steps": 1000000,
               "train.batch_size": 64, "train.lr": 3e-4, "model.encoder_width": 0.5, "model.d_model": 256,
               "model.nblocks": 2, "model.num_heads": 8, "model.dim_head": 32, "train.log_every": 50,
               "train.ckpt_every": 1000000},
    "tiny": {"data.data_dir": "runs/fk2plan_small", "data.n_train_scenes": 8, "train.steps": 20,
             "train.batch_size": 4, "model.d_model": 64, "model.nblocks": 1, "model.num_heads": 2,
             "model.dim_head": 32, "model.encoder_width": 0.25, "train.log_every": 5, "train.ckpt_every": 10},
}


def _load(cfg):
    from sdjax.data import fk2plan

    return fk2plan.load_fk2plan(cfg.data.data_dir)


def train_data(cfg: ExperimentConfig):
    from sdjax.tasks.arm.representation import ArmWindows

    data = _load(cfg)
    train_ids, _ = data.split(cfg.data.n_train_scenes)
    return ArmWindows(data.trajs, data.pcds, train_ids, n_points=cfg.data.n_points, horizon=cfg.model.horizon - 1)


# The scene-collision guide's settings (sdjax.tasks.arm.objectives.collision_guide), named as the --collision-*
# options of sdjax-eval and the keys of eval records; --collision-scale (0: off) switches the guide on.
COLLISION_DEFAULTS = {"collision_margin": 0.03, "collision_frames": 16, "collision_chord": 0, "collision_inner": 1,
                      "collision_t_max": -1, "collision_clip": 0.1, "collision_relax": False}


def add_eval_arguments(parser) -> None:
    parser.add_argument("--sim", default="mjx", choices=["mjx"], help="physics backend of the closed-loop rollout")
    parser.add_argument("--planner", default="diffusion", choices=["diffusion", "straight_line"],
                        help="straight_line: a scene-blind baseline whose plan runs linearly to the goal (no model)")
    parser.add_argument("--sampler", default="ddpm", choices=["ddpm", "ddim"],
                        help="ddpm: all T = 30 steps (the original); ddim: --ddim-steps deterministic steps")
    parser.add_argument("--ddim-steps", type=int, default=5)
    parser.add_argument("--clip-x0", type=float, default=1.0,
                        help="clip the predicted x0 to +-this in normalised joints (0: off, as the original)")
    parser.add_argument("--cases-per-scene", type=int, default=64)
    parser.add_argument("--max-scenes", type=int, default=-1, help="evaluate the first N unseen scenes (-1 all)")
    parser.add_argument("--batch-size", type=int, default=0, help="episodes per jitted batch (0: all at once)")
    parser.add_argument("--guidance", default="all_frame_exp", help="all_frame_exp | last_frame | all_frame | none")
    parser.add_argument("--guidance-scale", type=float, default=0.2)
    parser.add_argument("--guidance-inner", type=int, default=1,
                        help="clipped goal-guide steps per denoising step (1: the original); with --sampler ddim, "
                             "T / --ddim-steps gives the goal guide the reach it has under DDPM")
    parser.add_argument("--collision-scale", type=float, default=0.0,
                        help="lambda of the scene-collision guide (sdjax addition; 0: off, as the original)")
    parser.add_argument("--collision-margin", type=float, default=COLLISION_DEFAULTS["collision_margin"],
                        help="clearance (m) below which an arm sphere is pushed out of its scene's geoms")
    parser.add_argument("--collision-frames", type=int, default=COLLISION_DEFAULTS["collision_frames"],
                        help="plan frames (after the inpainted frame 0) the collision guide acts on")
    parser.add_argument("--collision-chord", type=int, default=COLLISION_DEFAULTS["collision_chord"],
                        help="also guide this many points of the straight joint-space segment from the current state "
                             "to the PD target (frame 10), the path the PD motion heads along (0: off)")
    parser.add_argument("--collision-inner", type=int, default=COLLISION_DEFAULTS["collision_inner"],
                        help="clipped collision-guide steps per denoising step (each clip is +-0.1, so one step "
                             "cannot undo a deep penetration)")
    parser.add_argument("--collision-t-max", type=int, default=COLLISION_DEFAULTS["collision_t_max"],
                        help="the collision guide acts at denoising steps t <= this only (-1: all T), to save its cost")
    parser.add_argument("--collision-clip", type=float, default=COLLISION_DEFAULTS["collision_clip"],
                        help="each collision-guide step moves every normalised joint by at most this much")
    parser.add_argument("--collision-relax", action="store_true",
                        help="lower each arm sphere's margin to its clearance at the goal and at the current state, "
                             "so goals beside an obstacle are not pushed away from")
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--compact-segment", type=int, default=25,
                        help="run the closed loop in segments of this many planning steps and drop the arrived "
                             "episodes between them, so the last hard cases do not keep the whole batch planning "
                             "(0: one program for all steps; same dynamics, other random draws)")
    parser.add_argument("--compact-factor", type=int, default=4,
                        help="the batch shrinks by this factor at a time (each size compiles once)")
    parser.add_argument("--compact-min", type=int, default=-1,
                        help="the smallest batch the rollout shrinks to (-1: batch / 32, between 8 and 64; a GPU "
                             "gains little below 64, a CPU's cost keeps falling with the batch)")
    parser.add_argument("--compact-precompile", action=argparse.BooleanOptionalAction, default=False,
                        help="compile every batch size of the compacting loop at the start, in parallel threads, "
                             "sizes the loop never reaches included (default: compile a size when the batch first "
                             "shrinks to it; on the 2-core CPU precompiling was slower, a many-core GPU host is "
                             "not measured yet)")
    parser.add_argument("--ompl-time", type=float, default=2.0, help="RRT-Connect time limit per problem (s)")
    parser.add_argument("--ompl-cases-per-scene", type=int, default=-1,
                        help="OMPL baseline on the first N cases of each scene (-1 all, 0 skip)")
    parser.add_argument("--ompl-workers", type=int, default=1, help="processes for the OMPL baseline")
    parser.add_argument("--seed", type=int, default=0)


def test_cases(data, n_train_scenes: int, cases_per_scene: int, max_scenes: int = -1):
    """The test problems of the unseen scenes: (scene ids (C,), start (C, 7), goal (C, 7)) in radians.

    Per scene, the first ``cases_per_scene`` of its ``test_problems.pkl`` pairs when the dataset has them (sdjax
    data made with ``--test-problems``), else the start and last frames of its first trajectories (the original's
    test cases). ``max_scenes`` > 0 keeps the first that many unseen scenes.
    """
    _, test_ids = data.split(n_train_scenes)
    if max_scenes > 0:
        test_ids = test_ids[:max_scenes]
    sids, q0, qg = [], [], []
    for sid in test_ids:
        if sid in data.problems:
            pr = data.problems[sid][:cases_per_scene]
            pairs = [(p[0], p[1]) for p in pr]
        else:
            pairs = [(t[0], t[-1]) for s, t in data.trajs if s == sid][:cases_per_scene]
        sids += [sid] * len(pairs)
        q0 += [a for a, _ in pairs]
        qg += [b for _, b in pairs]
    if not sids:
        raise ValueError(f"no test cases: {len(test_ids)} unseen scenes with neither test problems nor trajectories")
    return np.array(sids), np.asarray(q0, np.float32), np.asarray(qg, np.float32)


def collision_options(**given) -> dict:
    """:data:`COLLISION_DEFAULTS` updated with ``given`` (names as the ``--collision-*`` options: collision_margin,
    ...); an unknown name is an error."""
    unknown = sorted(set(given) - set(COLLISION_DEFAULTS))
    if unknown:
        raise TypeError(f"unknown collision-guide option(s) {unknown}: expected some of {sorted(COLLISION_DEFAULTS)}")
    return {**COLLISION_DEFAULTS, **given}


def planning_guides(guidance: str = "all_frame_exp", guidance_scale: float = 0.2, collision_scale: float = 0.0,
                    guidance_inner: int = 1, **collision) -> tuple:
    """The planner's guides: the goal guide (``guidance`` "none" for none; ``guidance_inner`` clipped steps per
    denoising step), then the scene-collision guide when ``collision_scale`` > 0, set by ``collision`` (the names
    and defaults of :data:`COLLISION_DEFAULTS`, the ``--collision-*`` options of ``sdjax-eval --exp arm_franka``)."""
    from sdjax.tasks.arm.objectives import collision_guide, goal_guide

    c = collision_options(**collision)
    guides = () if guidance == "none" else (goal_guide(guidance, scale=guidance_scale, inner_steps=guidance_inner),)
    if collision_scale > 0:
        guides += (collision_guide(collision_scale, c["collision_margin"], c["collision_frames"],
                                   chord=c["collision_chord"], clip=c["collision_clip"],
                                   inner_steps=c["collision_inner"], t_max=c["collision_t_max"],
                                   relax=c["collision_relax"]),)
    return guides


def make_plan_fn(loaded, guide, horizon: int, *, sampler: str = "ddpm", ddim_steps: int = 5,
                 clip_x0: float | None = 1.0):
    """plan_fn(state=(params, context[, geoms]), x_now, goal, key) -> (B, 65, 7): guided DDPM (or DDIM) with
    frame 0 inpainted to the current state. ``guide``: None (no guidance), a Guide or a tuple of Guides; a state
    with per-world scene ``geoms`` puts them in the guidance cond (``cond["geoms"]``, for the collision guide).
    ``clip_x0`` clips the predicted x0 to +-clip_x0 (normalised joints lie in [-1, 1]); None or 0 leaves it
    free, as the original."""
    from flax import nnx

    from sdjax import diffusion

    if sampler not in ("ddpm", "ddim"):
        raise ValueError(f"sampler: expected 'ddpm' or 'ddim', got {sampler!r}")
    module = loaded.module()
    graphdef, _ = nnx.split(module)
    sched = loaded.schedule
    L = horizon
    guides = () if guide is None else tuple(guide) if isinstance(guide, (tuple, list)) else (guide,)
    clip_x0 = float(clip_x0) if clip_x0 else None

    def eps_fn(st, x_t, t, cond):
        return nnx.merge(graphdef, st)(x_t, t, cond["context"])

    def plan_fn(state, x_now, goal, key):
        st, context, *geoms = state
        B = x_now.shape[0]
        values = jnp.zeros((B, L, 7), x_now.dtype).at[:, 0].set(x_now)
        mask = jnp.zeros((B, L, 7), bool).at[:, 0].set(True)
        obs = diffusion.Observation(values=values, mask=mask)
        cond = {"context": context, "goal": goal, "start": x_now}
        if geoms:
            cond["geoms"] = geoms[0]
        if sampler == "ddim":
            return diffusion.sample_ddim(eps_fn, st, sched, cond, key, (B, L, 7), num_steps=ddim_steps, eta=0.0,
                                         guides=guides, obs=obs, clip_x0=clip_x0)
        return diffusion.sample_ddpm(eps_fn, st, sched, cond, key, (B, L, 7), guides=guides, obs=obs,
                                     clip_x0=clip_x0)

    return module, plan_fn


def plan_motions(cfg: ExperimentConfig, loaded, data, sids, q0, qg, *, guidance: str = "all_frame_exp",
                 guidance_scale: float = 0.2, sampler: str = "ddpm", ddim_steps: int = 5,
                 clip_x0: float | None = 1.0, seed: int = 0, collision_scale: float = 0.0,
                 near_frames: int = 16, guidance_inner: int = 1, **collision) -> dict:
    """One open-loop plan (the model's ``horizon`` frames from the start, frame 0 inpainted) per problem, scored
    kinematically against the scene's primitives; no physics (``evaluate`` runs the closed loop in MJX).

    Args:
      data: the FK2Plan dataset (:func:`sdjax.data.fk2plan.load_fk2plan`). sids (C,), q0, qg (C, 7): problems
        as from :func:`test_cases`. guidance: a goal-guidance kind or "none".
    Returns:
      dict with qpos (C, L, 7) planned joints (rad, clipped to the limits), scene_points (C, N, 3) the clouds the
      model saw, goal_xyz (C, 3) end-effector goal positions, min_clearance (C,) m over the plan's frames,
      min_clearance_near (C,) m over frames 1..``near_frames`` (those the closed loop tracks; frame 10 is the PD
      target), collided (C,) bool, start_dist / final_dist (C,) rad from the first / last frame to the goal.
      ``collision_scale`` > 0 adds the scene-collision guide (as ``--collision-scale`` of the closed loop), set by
      ``collision`` (:data:`COLLISION_DEFAULTS`).
    """
    from flax import nnx

    from sdjax.data import fk2plan
    from sdjax.data import tabletop as tt
    from sdjax.robots import franka

    sids, q0, qg = np.asarray(sids), np.asarray(q0, np.float32), np.asarray(qg, np.float32)
    guide = planning_guides(guidance, guidance_scale, collision_scale, guidance_inner, **collision)
    module, plan_fn = make_plan_fn(loaded, guide, cfg.model.horizon, sampler=sampler, ddim_steps=ddim_steps,
                                   clip_x0=clip_x0)
    _, st = nnx.split(module)
    rng = np.random.default_rng(seed)
    n = cfg.data.n_points
    pts = np.stack([data.pcds[s][rng.choice(len(data.pcds[s]), n, replace=len(data.pcds[s]) < n), :3]
                    for s in sids]).astype(np.float32)
    context = module.condition(jnp.asarray(pts))
    state = (st, context)
    if collision_scale > 0:  # the collision guide reads each plan's own scene
        state += ({k: jnp.asarray(v) for k, v in tt.stack_scene_arrays([data.primitives[s] for s in sids]).items()},)
    args = (state, franka.normalize_joints(jnp.asarray(q0)), franka.normalize_joints(jnp.asarray(qg)),
            jax.random.PRNGKey(seed))
    t0 = time.perf_counter()
    compiled = jax.jit(plan_fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    x = jax.block_until_ready(compiled(*args))
    plan_s = time.perf_counter() - t0 - compile_s
    model = franka.load_franka()
    q = np.clip(np.asarray(franka.denormalize_joints(x)), np.asarray(model.lower), np.asarray(model.upper))
    clearance = fk2plan.make_clearance_fn(model)
    per_frame = np.stack([np.asarray(clearance({k: jnp.asarray(v) for k, v in tt.scene_arrays(data.primitives[s]).items()},
                                               jnp.asarray(q[c], jnp.float32))) for c, s in enumerate(sids)])
    min_cl = per_frame.min(axis=1)
    goal_xyz = np.stack([np.asarray(franka.ee_pose(model, jnp.asarray(g))[0]) for g in qg])
    return {"qpos": q, "scene_points": pts, "goal_xyz": goal_xyz, "min_clearance": min_cl,
            "min_clearance_near": per_frame[:, 1 : near_frames + 1].min(axis=1), "collided": min_cl < 0,
            "start_dist": np.linalg.norm(q[:, 0] - qg, axis=-1), "final_dist": np.linalg.norm(q[:, -1] - qg, axis=-1),
            "scene_id": sids, "plan_s": plan_s, "compile_s": compile_s}


def _chunks(n: int, batch_size: int):
    """[(start, stop)] covering range(n) in equal static-size batches (the last one is padded by the caller)."""
    bs = n if batch_size <= 0 else min(batch_size, n)
    return bs, [(a, min(a + bs, n)) for a in range(0, n, bs)]


def evaluate(cfg: ExperimentConfig, loaded, args) -> dict:
    """Closed-loop MJX evaluation on the unseen scenes + the OMPL baseline on the same problems.

    Returns success, avg_steps (failures count ``max_steps``), collision_rate, wall_s (the jitted rollouts, compile
    excluded), wall_s_per_episode, compile_s and ``ompl`` {cases, success, mean_plan_s, ...}.
    """
    from flax import nnx

    from sdjax.data import fk2plan
    from sdjax.data import tabletop as tt
    from sdjax.robots import franka
    from sdjax.sim import arm_rollout as ar

    opt = lambda name, default: getattr(args, name, default)  # noqa: E731
    if opt("sim", "mjx") != "mjx":
        raise ValueError(f"--sim: only 'mjx' is implemented, got {opt('sim', None)!r}")
    data = _load(cfg)
    if not data.primitives:
        raise ValueError(f"{cfg.data.data_dir}: no scene_primitives.pkl; the rollout needs the scenes' geometry "
                         "(sdjax-generated FK2Plan data has it)")
    sids, q0, qg = test_cases(data, cfg.data.n_train_scenes, opt("cases_per_scene", 64), opt("max_scenes", -1))
    n = len(sids)
    model = franka.load_franka()
    _, mx = ar.make_mjx_model(model)
    geoms_all = tt.stack_scene_arrays([data.primitives[s] for s in sids])
    # One point draw per unique scene (the original samples test points with seed 0, i.e. the same for every case
    # of a scene); each scene is encoded once per episode and its tokens gathered per world, so the encoder's
    # (N, N) kNN runs S times, not B times (B x 4096^2 floats would not fit for 2560 worlds).
    rng = np.random.default_rng(opt("seed", 0))
    uniq = list(dict.fromkeys(sids.tolist()))
    scene_idx = np.array([uniq.index(s) for s in sids], np.int32)
    chunk = min(8, len(uniq))
    n_pad = -len(uniq) % chunk
    pts_u = np.stack([data.pcds[s][rng.choice(len(data.pcds[s]), cfg.data.n_points,
                                               replace=len(data.pcds[s]) < cfg.data.n_points), :3]
                      for s in uniq + uniq[:1] * n_pad])
    kind = opt("guidance", "all_frame_exp")
    col_scale = opt("collision_scale", 0.0)
    col_opts = {k: opt(k, v) for k, v in COLLISION_DEFAULTS.items()}
    guide = planning_guides(kind, opt("guidance_scale", 0.2), col_scale, opt("guidance_inner", 1), **col_opts)
    sampler, ddim_steps = opt("sampler", "ddpm"), opt("ddim_steps", 5)
    module, plan_fn = make_plan_fn(loaded, guide, cfg.model.horizon, sampler=sampler, ddim_steps=ddim_steps,
                                   clip_x0=opt("clip_x0", 1.0))
    graphdef, st = nnx.split(module)
    max_steps = opt("max_steps", 300)
    planner = opt("planner", "diffusion")
    if planner == "straight_line":
        plan_fn = ar.straight_line_planner(cfg.model.horizon - 1)
        sampler = kind = "straight_line"

    bs, spans = _chunks(n, opt("batch_size", 0))
    seg = opt("compact_segment", 25)
    cmin = opt("compact_min", -1)
    cmin = min(64, max(8, bs // 32)) if cmin < 0 else cmin
    compaction = dict(segment=seg, factor=opt("compact_factor", 4), min_batch=min(cmin, bs),
                      precompile=opt("compact_precompile", False))
    if planner == "straight_line":
        shared, pf = None, (lambda s, x, g, k: plan_fn(None, x, g, k))  # noqa: E731
    else:
        shared = st
        pf = lambda s, x, g, k: plan_fn((s[0],) + tuple(s[1]), x, g, k)  # noqa: E731

    @jax.jit
    def encode(st, points_u, scene_idx):  # each unique scene once, its tokens gathered per world
        net = nnx.merge(graphdef, st)
        ctx = jax.lax.map(net.condition, points_u.reshape((-1, chunk) + points_u.shape[1:]))
        return ctx.reshape((-1,) + ctx.shape[2:])[scene_idx]

    base_key = jax.random.PRNGKey(opt("seed", 0))
    parts, wall, compile_s, sizes = [], 0.0, 0.0, []
    pts_dev = jnp.asarray(pts_u)
    for k, (a, b) in enumerate(spans):
        idx = np.arange(a, a + bs).clip(max=b - 1)  # pad the last batch by repeating its last case
        geoms = {name: jnp.asarray(v[idx]) for name, v in geoms_all.items()}
        per_world = None
        if planner != "straight_line":
            sidx = jnp.asarray(scene_idx[idx])
            if k == 0:  # every batch has the same shapes (the last one is padded)
                t0 = time.perf_counter()
                encode_c = encode.lower(st, pts_dev, sidx).compile()
                compile_s += time.perf_counter() - t0
            t0 = time.perf_counter()
            context = jax.block_until_ready(encode_c(st, pts_dev, sidx))
            wall += time.perf_counter() - t0
            per_world = (context, geoms) if col_scale > 0 else (context,)
        timings = {}
        # --compact-segment 0: one while_loop runs every planning step of the batch
        res = ar.rollout_compacting(mx, model, pf, shared, per_world, jnp.asarray(q0[idx]), jnp.asarray(qg[idx]),
                                    geoms, jax.random.fold_in(base_key, k), max_steps=max_steps, timings=timings,
                                    **compaction)
        wall += timings["run_s"]
        compile_s += timings["compile_s"]
        sizes.append(timings["sizes"])
        parts.append({key: np.asarray(v)[: b - a] for key, v in res.items() if np.ndim(v) >= 1})
    res = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out = ar.summarize(res, max_steps)
    trained = getattr(loaded, "trained_data", None) or cfg.data
    out.update(
        planner=planner, wall_s=wall, wall_s_per_episode=wall / n, compile_s=compile_s, batch_size=bs, scenes=int(len(set(sids))),
        compaction=(compaction | {"sizes_steps": sizes}) if seg > 0 else None,
        cases_per_scene=opt("cases_per_scene", 64), max_steps=max_steps, sampler=sampler,
        ddim_steps=ddim_steps if sampler == "ddim" else None, diffusion_steps=cfg.diffusion.steps,
        guidance=kind, guidance_scale=opt("guidance_scale", 0.2), guidance_inner=opt("guidance_inner", 1),
        collision_scale=col_scale, **{k: v if col_scale > 0 else None for k, v in col_opts.items()}, clip_x0=opt("clip_x0", 1.0),
        schedule=cfg.diffusion.schedule,
        mean_min_clearance_m=float(np.mean(res["min_clearance"])),
        mean_start_dist_rad=float(np.mean(np.linalg.norm(q0 - qg, axis=-1))),
        mean_final_dist_rad=float(np.mean(res["final_dist"])),
        per_case={"success": res["success"].astype(int).tolist(),
                  "steps": res["steps"].tolist(), "collided": res["collided"].astype(int).tolist(),
                  "first_collision_step": res["first_collision_step"].tolist(),
                  "final_dist_rad": np.round(res["final_dist"], 4).tolist(),
                  "min_clearance_m": np.round(res["min_clearance"], 4).tolist()},
        model={"encoder": cfg.model.encoder, "d_model": cfg.model.d_model, "nblocks": cfg.model.nblocks,
               "n_points": cfg.data.n_points, "train_steps": int(loaded.step), "batch_size": cfg.train.batch_size,
               "trained_on": {"data_dir": trained.data_dir, "train_scenes": trained.n_train_scenes,
                              "trajectories": loaded.meta.get("trajectories")}},
        data={"dir": cfg.data.data_dir, "train_scenes": len(data.split(cfg.data.n_train_scenes)[0]),
              "trajectories": len(data.trajs), "test_problems": "test_problems.pkl" if data.problems else
              "start/goal of test trajectories"},
    )
    if opt("figures", False) and planner == "diffusion":  # open-loop plans of each scene's first case, to draw
        first = np.array([int(np.flatnonzero(sids == s)[0]) for s in uniq[:4]])
        out["_plans"] = plan_motions(cfg, loaded, data, sids[first], q0[first], qg[first], guidance=kind,
                                     guidance_scale=opt("guidance_scale", 0.2), sampler=sampler, ddim_steps=ddim_steps,
                                     clip_x0=opt("clip_x0", 1.0), seed=opt("seed", 0),
                                     guidance_inner=opt("guidance_inner", 1))
    # OMPL baseline on the same problems (the first --ompl-cases-per-scene of each scene).
    per = opt("ompl_cases_per_scene", -1)
    if per != 0:
        sel = np.concatenate([np.nonzero(sids == s)[0][: (None if per < 0 else per)] for s in dict.fromkeys(sids)])
        ok, plan_s = fk2plan.solve_problems(
            [data.primitives[s] for s in sids[sel]], q0[sel], qg[sel], time_limit=opt("ompl_time", 2.0),
            workers=opt("ompl_workers", 1), seed=opt("seed", 0))
        solved = plan_s[ok]
        out["ompl"] = {
            "planner": "RRT-Connect (OMPL), no simplification", "cases": int(len(sel)), "time_limit_s":
            opt("ompl_time", 2.0), "success": float(ok.mean()), "mean_plan_s": float(plan_s.mean()),
            "mean_plan_s_solved": float(solved.mean()) if len(solved) else None,
            "diffusion_success_same_cases": float(res["success"][sel].mean()),
        }
    return out


def print_table(rec: dict) -> None:
    """A one-screen summary of an evaluation record (``sdjax-eval`` calls this instead of dumping the JSON)."""
    o = rec.get("ompl") or {}
    sampler = (f"DDIM {rec.get('ddim_steps')}" if rec.get("sampler") == "ddim" else "straight-line planner (no model)"
               if rec.get("planner") == "straight_line" else f"DDPM {rec.get('diffusion_steps')}")
    print(f"arm_franka on {rec.get('machine')}: {rec['episodes']} episodes in {rec['scenes']} unseen scenes, {sampler}, "
          f"guidance {rec.get('guidance')} x {rec.get('guidance_scale')}"
          + (f" (inner {rec['guidance_inner']})" if (rec.get("guidance_inner") or 1) > 1 else "")
          + (f" + collision x {rec['collision_scale']}" if rec.get("collision_scale") else ""))
    print(f"  success {rec['success']:.3f}  collision rate {rec['collision_rate']:.3f}  success w/o collision "
          f"{rec['success_collision_free']:.3f}  avg steps {rec['avg_steps']:.1f}")
    col = rec.get("collisions") or {}
    if col.get("collided"):
        print(f"  collisions: {col['collided']} episodes, the tracked plan in collision at first contact in "
              f"{col['plan']}, clear in {col['execution']} (PD execution); median first-contact step "
              f"{col['first_step_median']:.0f}")
    print(f"  wall {rec['wall_s']:.2f} s ({rec['wall_s_per_episode']:.4f} s / episode), compile {rec['compile_s']:.1f} s")
    c = rec.get("compaction")
    if c:
        print(f"  loop: {c['segment']}-step segments; (batch, steps) of each batch: {c['sizes_steps']}")
    if o:
        print(f"  OMPL RRT-Connect on {o['cases']} of the same problems: success {o['success']:.3f}, mean plan "
              f"{o['mean_plan_s']:.3f} s")


def figures(cfg: ExperimentConfig, res: dict, out_dir, *, label: str | None = None, frames: int = 5,
            max_plans: int = 2) -> list:
    """``arm_[<label>_]<case>.png``: planned motions (``res["_plans"]``, from :func:`plan_motions`; ``evaluate``
    adds them with ``--figures``) as frame strips over the scene cloud, the goal's end-effector position in red."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    from sdjax.viz import figures as F

    plans = res.get("_plans")
    if plans is None:
        return []
    paths = []
    for c in range(min(max_plans, len(plans["qpos"]))):
        path = Path(out_dir) / f"arm_{label + '_' if label else ''}{c}.png"
        state = "collides" if plans["collided"][c] else f"clearance {100 * plans['min_clearance'][c]:.1f} cm"
        fig = F.arm_strip(plans["qpos"][c], path, frames=frames, scene_points=plans["scene_points"][c],
                          goal=plans["goal_xyz"][c],
                          title=f"arm_franka plan {c} ({label or res.get('guidance', '')}): {state}, distance to goal "
                                f"{plans['start_dist'][c]:.2f} -> {plans['final_dist'][c]:.2f} rad")
        plt.close(fig)
        paths.append(path)
    return paths
