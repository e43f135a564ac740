"""Goal-guidance objectives for arm planning (SceneDiffuser eq. A11 and its L1 variants), per sample.

All objectives are ``phi(x (L, 7), cond) -> scalar`` in normalised joint space, with ``cond["goal"]`` (7,) the
normalised goal configuration; the guidance step increases phi (``sdjax.diffusion.Guide``; the original uses
Delta = clip(lambda * grad phi, +-0.1), i.e. ``clip_order="after_scale"``, lambda 0.2).

A11 (``all_frame_exp``): phi = sum_i exp(1 / max(d_i, d_min)), d_i = ||x_i - goal||_1, d_min = 0.01. In float32
exp(1/d) overflows for d < 0.0113 (and is inf at the clamp 0.01), and its gradient
  d phi / d x_ik = -exp(1/d_i) / d_i^2 * sign(x_ik - goal_k)      (0 where d_i is clamped)
overflows already for d < ~0.0125. :func:`a11_stable` returns the log of phi (finite: a logsumexp) as its value,
and through a custom VJP the naive gradient above, computed in log space as exp(1/d - 2 log d) and capped at
``grad_cap``. Wherever the naive gradient is finite and below the cap the two agree exactly; after the
original's clip(lambda g, +-0.1) the updates agree wherever the naive update is defined (lambda * grad_cap >> 0.1).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

D_MIN = 0.01
GRAD_CAP = 1e12


def _dist_l1(x, goal):
    return jnp.sum(jnp.abs(x - goal[None]), axis=-1)


def a11_naive(x: jax.Array, cond) -> jax.Array:
    """The original objective, overflow and all: sum_i exp(1 / clamp(d_i, min=0.01)). x: (L, 7)."""
    d = jnp.maximum(_dist_l1(x, cond["goal"]), D_MIN)
    return jnp.sum(jnp.exp(1.0 / d))


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def _a11_log(x, goal, d_min, grad_cap):
    d = jnp.maximum(_dist_l1(x, goal), d_min)
    return jax.nn.logsumexp(1.0 / d)


def _a11_fwd(x, goal, d_min, grad_cap):
    return _a11_log(x, goal, d_min, grad_cap), (x, goal)


def _a11_bwd(d_min, grad_cap, res, ct):
    x, goal = res
    d_raw = _dist_l1(x, goal)
    d = jnp.maximum(d_raw, d_min)
    log_mag = 1.0 / d - 2.0 * jnp.log(d)  # log |d exp(1/d) / d d|
    mag = jnp.exp(jnp.minimum(log_mag, jnp.log(grad_cap)))
    mag = jnp.where(d_raw > d_min, mag, 0.0)  # torch.clamp passes no gradient below the clamp
    gx = -mag[:, None] * jnp.sign(x - goal[None])
    return ct * gx, jnp.zeros_like(goal)


_a11_log.defvjp(_a11_fwd, _a11_bwd)


def a11_stable(x: jax.Array, cond, d_min: float = D_MIN, grad_cap: float = GRAD_CAP) -> jax.Array:
    """Stable A11: value log(sum_i exp(1/max(d_i, d_min))), gradient = the naive A11 gradient (capped). x: (L, 7)."""
    return _a11_log(x, cond["goal"], float(d_min), float(grad_cap))


def l1_last_frame(x: jax.Array, cond) -> jax.Array:
    """``last_frame``: phi = -mean_k |x_last,k - goal_k|."""
    return -jnp.mean(jnp.abs(x[-1] - cond["goal"]))


def l1_all_frames(x: jax.Array, cond) -> jax.Array:
    """``all_frame``: phi = -mean_{i,k} |x_ik - goal_k|."""
    return -jnp.mean(jnp.abs(x - cond["goal"][None]))


OBJECTIVES = {"all_frame_exp": a11_stable, "all_frame_exp_naive": a11_naive, "last_frame": l1_last_frame,
              "all_frame": l1_all_frames}


def goal_guide(kind: str = "all_frame_exp", scale: float = 0.2, clip: float = 0.1, inner_steps: int = 1):
    """A ``sdjax.diffusion.Guide`` with the original's ordering: Delta = clip(scale * grad phi, +-clip), taken
    ``inner_steps`` times per denoising step (1: the original). The goal enters the planner through this guide
    only, and each step moves a joint by at most ``clip``, so a sampler with fewer denoising steps (DDIM) pulls
    less far unless it takes more steps per denoising step: T / num_steps restores the DDPM sampler's reach."""
    from sdjax.diffusion import Guide

    if kind not in OBJECTIVES:
        raise ValueError(f"goal guidance kind {kind!r}: expected one of {sorted(OBJECTIVES)}")
    if inner_steps < 1:
        raise ValueError(f"goal guidance inner steps: expected >= 1, got {inner_steps!r}")
    return Guide(OBJECTIVES[kind], scale=scale, mode="div_var", clip=clip, clip_order="after_scale",
                 inner_steps=int(inner_steps))


# ----------------------------------------------------------------------------------------------------------------
# Scene-collision guidance (an sdjax addition; the original guides toward the goal only and never counts collisions).

COLLISION_MARGIN = 0.03  # m
COLLISION_FRAMES = 16  # the first frames of each plan; frame 10 is the executed target
TARGET_FRAME = 10


def collision_objective(model, margin: float = COLLISION_MARGIN, frames: int = COLLISION_FRAMES, chord: int = 0,
                        target_frame: int = TARGET_FRAME, relax: bool = False):
    """phi(x (L, 7), cond) = -sum over frames 1..frames and arm spheres (link0 excluded) of
    max(0, margin - clearance) (m), the clearance of each collision sphere to the nearest geom of the sample's own
    scene (``cond["geoms"]``, one scene's :func:`sdjax.data.tabletop.scene_arrays`). x is in normalised joints.
    Zero (with zero gradient) once every sphere clears every geom by ``margin``.

    ``chord`` > 0 adds that many configurations evenly inside the straight joint-space segment from the current
    state (``cond["start"]``, normalised (7,); frame 0 without it) to ``target_frame`` (the PD target): the
    executed motion heads along that chord, not along the plan's frames, so a plan whose frames clear the scene can
    still be driven through it (on the CPU evaluation set, 9 of the unguided planner's 32 collisions came with a
    collision-free tracked plan; docs/results_arm.md).

    ``relax``: each sphere's margin becomes min(margin, its clearance at the goal, its clearance at the current
    state), floored at 0 (both from ``cond``, no gradient). A goal that itself lies within ``margin`` of the scene
    (the hand reaching beside a box) then costs nothing, where a fixed margin pushes plans away from it. On the
    CPU evaluation set relaxing the 3 cm guide changed none of its 96 verdicts (the per-case lists of
    docs/results/arm_franka.json); a smaller ``margin`` (1.5 cm) is what raised success."""
    from sdjax.data import tabletop as tt
    from sdjax.robots import franka

    mask = jnp.asarray(model.sphere_link > 0)
    radii = jnp.asarray(model.sphere_radius, jnp.float32)
    s = jnp.arange(1, chord + 1, dtype=jnp.float32)[:, None] / (chord + 1)

    def sphere_cl(geoms, q):  # (S,) clearance (m) of each sphere at joints q (7,) rad
        return tt.sphere_clearance(geoms, franka.sphere_centers(model, q), radii)

    def phi(x, cond):
        xs = x[1 : frames + 1]  # frame 0 is the inpainted current state
        # The current state: cond["start"] when given (the guides see the posterior mean, whose frame 0 is only
        # re-inpainted after the step), else frame 0.
        x0 = cond["start"] if "start" in cond else x[0]
        if chord:
            xs = jnp.concatenate([xs, x0[None] + s * (x[target_frame] - x0)[None]])
        q = franka.denormalize_joints(xs)
        m = margin
        if relax:
            ends = franka.denormalize_joints(jnp.stack([cond["goal"], x0]))
            end_cl = jnp.min(jax.vmap(lambda e: sphere_cl(cond["geoms"], e))(ends), axis=0)  # (S,)
            m = jax.lax.stop_gradient(jnp.clip(end_cl, 0.0, margin))

        def one(qi):
            return jnp.sum(jnp.where(mask, jax.nn.relu(m - sphere_cl(cond["geoms"], qi)), 0.0))

        return -jnp.sum(jax.vmap(one)(q))

    return phi


@functools.lru_cache(maxsize=8)
def _collision_guide_cached(model_key, scale, margin, frames, clip, chord, inner_steps, t_max, relax):
    from sdjax.diffusion import Guide
    from sdjax.robots import franka

    model = franka.load_franka()
    return Guide(collision_objective(model, margin, frames, chord, relax=relax), scale=scale, mode="div_var",
                 clip=clip, clip_order="after_scale", inner_steps=inner_steps, t_max=t_max)


def collision_guide(scale: float = 1.0, margin: float = COLLISION_MARGIN, frames: int = COLLISION_FRAMES,
                    clip: float = 0.1, chord: int = 0, inner_steps: int = 1, t_max: int | None = None,
                    relax: bool = False):
    """A ``Guide`` pushing the first ``frames`` frames of each plan (and ``chord`` points of the segment from the
    current state to the PD target, see :func:`collision_objective`) out of its scene's geoms (needs
    ``cond["geoms"]``), ``inner_steps`` clipped steps per denoising step, at the denoising steps t <= ``t_max``
    only (None: all); ``relax`` lowers each sphere's margin to its clearance at the goal and the current state
    (see :func:`collision_objective`). Cached per settings, so repeated calls give the same (hashable) guide and
    no recompile."""
    if not scale > 0:
        raise ValueError(f"collision guidance scale: expected > 0, got {scale!r}")
    if chord < 0:
        raise ValueError(f"collision guidance chord points: expected >= 0, got {chord!r}")
    if inner_steps < 1:
        raise ValueError(f"collision guidance inner steps: expected >= 1, got {inner_steps!r}")
    return _collision_guide_cached("panda", float(scale), float(margin), int(frames), float(clip), int(chord),
                                   int(inner_steps), None if t_max is None or t_max < 0 else int(t_max), bool(relax))
