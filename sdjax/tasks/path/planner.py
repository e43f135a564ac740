"""Diffusion planning of a batch of episodes as one jitted program: scene encoding once per episode, then the
rollout loop (:mod:`rollout`) whose every step is a guided, inpainted DDPM/DDIM sample."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from sdjax import diffusion
from sdjax.tasks.path import objectives as O
from sdjax.tasks.path import rollout as R
from sdjax.tasks.path.episodes import EpisodeSet


@dataclasses.dataclass(frozen=True)
class PlanConfig:
    """Test-time planning settings (original ``plan.sh``: optimizer lambda 1.0, planner lambda 0.2, div_var, clip 0.1).

    Attributes:
      fixed_frames: inpainted frames (1, 7, 15, 23, 31).
      collision_scale: lambda of the collision objective A9 (0 = off).
      goal_scale: lambda of the goal objective (0 = off).
      objective: goal objective name (:data:`objectives.GOAL_OBJECTIVES`).
      collision_mode: "field" (precomputed A9 grid) or "points" (exact A9 on the cloud).
      method: "ddpm" or "ddim"; ddim_steps for DDIM.
      env_adaption: rotated alternatives when a step collides.
      robot_top: top of the robot band (0.6 config, 3.0 in plan.sh).
      batch_size: episodes per compiled batch (the last batch is padded).
      max_steps: planning steps per episode.
      guide_steps: guidance gradient steps per denoising step (``Guide.inner_steps``; 1 = the original). With
        DDIM's few steps, more inner steps give the guidance back the pull it has over all T DDPM steps.
    """

    fixed_frames: int = 15
    collision_scale: float = 1.0
    goal_scale: float = 0.2
    objective: str = "all_frame_exp"
    collision_mode: str = "field"
    method: str = "ddpm"
    ddim_steps: int | None = None
    env_adaption: bool = True
    robot_top: float = 0.6
    batch_size: int = 64
    max_steps: int = 150
    guide_steps: int = 1


def make_guides(pc: PlanConfig) -> tuple:
    """Collision (optimizer) then goal (planner) guides, both div_var with the per-element clip 0.1 before scaling."""
    g = []
    if pc.collision_scale > 0:
        g.append(diffusion.Guide(O.CollisionPhi(mode=pc.collision_mode, top=pc.robot_top), scale=pc.collision_scale,
                                 inner_steps=pc.guide_steps))
    if pc.goal_scale > 0:
        g.append(diffusion.Guide(O.GoalPhi(pc.objective), scale=pc.goal_scale, inner_steps=pc.guide_steps))
    return tuple(g)


def make_batch_rollout(module: nnx.Module, schedule, pc: PlanConfig, horizon: int = 32):
    """Jitted ``fn(state, scene_points, heights, fields, scene_idx (B,), start (B, 2), goal (B, 2), key)``
    -> :class:`rollout.RolloutResult`, with ``state = nnx.split(module)[1]``."""
    graphdef, _ = nnx.split(module)
    guides = make_guides(pc)
    rcfg = R.RolloutConfig(fixed_frames=pc.fixed_frames, horizon=horizon, max_steps=pc.max_steps,
                           env_adaption=pc.env_adaption, top=pc.robot_top)

    def eps_fn(st, x_t, t, cond):
        return nnx.merge(graphdef, st)(x_t, t, cond["context"])

    def run(st, pts_all, hm_all, fl_all, sidx, start, goal, key):
        pts = pts_all[sidx]
        hm = jax.tree.map(lambda a: a[sidx], hm_all)
        fl = jax.tree.map(lambda a: a[sidx], fl_all)
        ctx = nnx.merge(graphdef, st).condition(pts)  # once per episode
        cond = {"context": ctx, "goal": goal, "field": fl, "points": pts[..., :3], "height": hm}
        shape = (start.shape[0], horizon, 2)

        def plan_fn(k, obs):
            if pc.method == "ddim":
                return diffusion.sample_ddim(eps_fn, st, schedule, cond, k, shape, num_steps=pc.ddim_steps,
                                             guides=guides, obs=obs)
            return diffusion.sample_ddpm(eps_fn, st, schedule, cond, k, shape, guides=guides, obs=obs)

        return R.rollout(plan_fn, start, goal, pts[..., :3], hm, key, rcfg)

    return jax.jit(run)


def run_episodes(module: nnx.Module, schedule, ep: EpisodeSet, pc: PlanConfig, *, seed: int = 0,
                 horizon: int = 32, progress: bool = False) -> tuple[dict, float, float]:
    """Plan every episode in batches of ``pc.batch_size``.

    Returns:
      (per-episode numpy arrays of :class:`rollout.RolloutResult` fields, wall seconds without the first compile,
      compile+first-batch seconds).
    """
    fn = make_batch_rollout(module, schedule, pc, horizon)
    _, st = nnx.split(module)
    pts, hm, fl = ep.device_scenes()
    E, B = len(ep), pc.batch_size
    outs = []
    t_first = t_rest = 0.0
    for bi, s in enumerate(range(0, E, B)):
        idx = np.arange(s, s + B)
        idx = np.minimum(idx, E - 1)  # pad with the last episode
        t0 = time.perf_counter()
        r = fn(st, pts, hm, fl, jnp.asarray(ep.scene_idx[idx]), jnp.asarray(ep.start[idx]), jnp.asarray(ep.goal[idx]),
               jax.random.fold_in(jax.random.key(seed), bi))
        r = jax.tree.map(np.asarray, jax.block_until_ready(r))
        dt = time.perf_counter() - t0
        if bi == 0:
            t_first = dt
        else:
            t_rest += dt
        n = min(B, E - s)
        outs.append({f.name: getattr(r, f.name)[:n] for f in dataclasses.fields(r)})
        if progress:
            print(f"  episodes {s + n}/{E}: {dt:.1f} s")
    res = {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}
    return res, t_rest, t_first
