"""Gradient guidance on the posterior mean (reference sections 2.3 and 2.5).

Each :class:`Guide` holds a per-sample objective ``phi(x (L, D), cond_i) -> scalar`` to be *increased* (the
original's phi = -loss). Its batch gradient is ``jax.vmap(jax.grad(phi))``, so one sample's update never depends on
the other samples (the original's batch means are a bug this avoids). Guides apply in sequence to the posterior mean,
each at the mean the previous one produced (the original applies its optimizer, then its planner).

Per guide and step, with g = grad phi(mu), w = scale(t) * schedule(t) and var = the step's posterior variance:

  ================  =====================  ===============================================
  clip_order        mode="div_var"         mode="normal"
  ================  =====================  ===============================================
  "before_scale"    w * clip(g)            w * clip(g) * var    (pose, motion, path guides)
  "after_scale"     clip(w * g)            clip(w * g) * var    (grasp and Franka guides)
  ================  =====================  ===============================================

clip(v) = clip(v, -clip, clip) per element (no clipping when ``clip=None``); the delta is then multiplied by
``dim_mask`` (zeros freeze dims, e.g. the grasp translation and wrist joints). A diagonal ``precondition`` P
replaces g by P g before the table and multiplies the delta by P after it: with x = z / P the normalised
coordinates z of physical units x (P = 1 / half-range), P g_z = g_x, so the step is clipped and scaled in
physical units (metres, radians) and mapped back to z, instead of being clipped per normalised unit. With
``inner_steps = n`` the guide takes n such steps, each at its own updated mean.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

GUIDE_MODES = ("div_var", "normal")
CLIP_ORDERS = ("before_scale", "after_scale")


def _to_nested_tuple(a: np.ndarray):
    if a.ndim == 0:
        return float(a)
    return tuple(_to_nested_tuple(x) for x in a)


@dataclasses.dataclass(frozen=True)
class Guide:
    """One guidance objective. Hashable, so a tuple of guides can be a static jit argument or a closure.

    Attributes:
      fn: ``phi(x (L, D), cond_i) -> scalar`` for ONE sample; cond_i is that sample's slice of the batched cond
        pytree. Differentiable in x. The update increases phi.
      scale: lambda, a float or a jnp-traceable callable ``scale(t) -> scalar`` of the int32 timestep t (e.g. a
        learned scale, appendix F).
      mode: "div_var" (the original's default: no variance factor) or "normal" (times the posterior variance).
      clip: per-element clip magnitude (default 0.1, the original's), or None.
      clip_order: "before_scale" (clip g, then scale) or "after_scale" (clip the scaled gradient).
      dim_mask: None or an array broadcastable to one sample's (L, D); the delta is multiplied by it. Stored as a
        nested tuple so the guide stays hashable.
      schedule: None or a jnp-traceable callable ``schedule(t) -> scalar`` multiplying the scale.
      inner_steps: number of gradient steps per denoising step (>= 1).
      precondition: None or a positive array broadcastable to (L, D): the gradient is multiplied by it before
        clipping and the delta after (a diagonal metric; see the module docstring). Stored as a nested tuple.
      box: None or (lo, hi), arrays broadcastable to (L, D) (+-inf for free dims): after each step the guided mean
        is clipped into the box (a projected gradient step, e.g. joint limits). Stored as nested tuples.
      t_max: None (every step) or the largest timestep t at which the guide acts; at t > t_max the guide is
        skipped (``lax.cond``: its objective is not evaluated), so a costly guide can act on the last, low-noise
        steps only.
    """

    fn: Callable[[jax.Array, Any], jax.Array]
    scale: float | Callable[[jax.Array], jax.Array] = 1.0
    mode: str = "div_var"
    clip: float | None = 0.1
    clip_order: str = "before_scale"
    dim_mask: Any = None
    schedule: Callable[[jax.Array], jax.Array] | None = None
    inner_steps: int = 1
    precondition: Any = None
    box: Any = None
    t_max: int | None = None

    def __post_init__(self):
        if not callable(self.fn):
            raise ValueError(f"Guide.fn: expected a callable phi(x, cond) -> scalar, got {type(self.fn).__name__}")
        if self.mode not in GUIDE_MODES:
            raise ValueError(f"Guide.mode: expected one of {GUIDE_MODES}, got {self.mode!r}")
        if self.clip_order not in CLIP_ORDERS:
            raise ValueError(f"Guide.clip_order: expected one of {CLIP_ORDERS}, got {self.clip_order!r}")
        if self.clip is not None and not (float(self.clip) > 0.0):
            raise ValueError(f"Guide.clip: expected a positive float or None, got {self.clip!r}")
        if not isinstance(self.inner_steps, (int, np.integer)) or self.inner_steps < 1:
            raise ValueError(f"Guide.inner_steps: expected an int >= 1, got {self.inner_steps!r}")
        if self.t_max is not None:
            if not isinstance(self.t_max, (int, np.integer)) or self.t_max < 0:
                raise ValueError(f"Guide.t_max: expected None or an int >= 0, got {self.t_max!r}")
            object.__setattr__(self, "t_max", int(self.t_max))
        if not callable(self.scale):
            object.__setattr__(self, "scale", float(self.scale))
        if self.schedule is not None and not callable(self.schedule):
            raise ValueError(f"Guide.schedule: expected None or a callable t -> weight, got {self.schedule!r}")
        if self.dim_mask is not None and not isinstance(self.dim_mask, (tuple, float)):
            m = np.asarray(self.dim_mask, dtype=np.float64)
            if m.ndim > 2:
                raise ValueError(f"Guide.dim_mask: expected a shape broadcastable to (L, D), got {m.shape}")
            object.__setattr__(self, "dim_mask", _to_nested_tuple(m))
        if self.precondition is not None and not isinstance(self.precondition, (tuple, float)):
            m = np.asarray(self.precondition, dtype=np.float64)
            if m.ndim > 2 or not np.all(np.isfinite(m)) or not np.all(m > 0):
                raise ValueError("Guide.precondition: expected positive finite values broadcastable to (L, D), "
                                 f"got shape {m.shape}")
            object.__setattr__(self, "precondition", _to_nested_tuple(m))
        if self.box is not None and not (isinstance(self.box, tuple) and len(self.box) == 2
                                         and all(isinstance(b, (tuple, float)) for b in self.box)):
            try:
                lo, hi = (np.asarray(b, dtype=np.float64) for b in self.box)
            except (TypeError, ValueError):
                raise ValueError(f"Guide.box: expected (lo, hi) arrays, got {self.box!r}") from None
            if lo.ndim > 2 or hi.ndim > 2 or np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
                raise ValueError("Guide.box: expected lo <= hi, broadcastable to (L, D)")
            object.__setattr__(self, "box", (_to_nested_tuple(lo), _to_nested_tuple(hi)))

    def weight(self, t: jax.Array) -> jax.Array:
        """The step's lambda: scale(t) * schedule(t) (scalar)."""
        w = self.scale(t) if callable(self.scale) else jnp.asarray(self.scale, jnp.float32)
        if self.schedule is not None:
            w = w * self.schedule(t)
        return w

    def delta(self, mu: jax.Array, cond: Any, t: jax.Array, var: jax.Array) -> jax.Array:
        """One guidance step's update for a batch of means mu (B, L, D) at scalar timestep t and variance var."""
        g = jax.vmap(jax.grad(self.fn))(mu, cond)
        p = None if self.precondition is None else jnp.asarray(self.precondition, mu.dtype)
        if p is not None:
            g = g * p
        w = self.weight(t).astype(mu.dtype)
        c = None if self.clip is None else float(self.clip)
        if self.clip_order == "before_scale":
            d = w * (g if c is None else jnp.clip(g, -c, c))
        else:
            d = w * g
            d = d if c is None else jnp.clip(d, -c, c)
        if self.mode == "normal":
            d = d * var.astype(mu.dtype)
        if p is not None:
            d = d * p
        if self.dim_mask is not None:
            d = d * jnp.asarray(self.dim_mask, mu.dtype)
        return d

    def apply(self, mu: jax.Array, cond: Any, t: jax.Array, var: jax.Array) -> jax.Array:
        """mu (B, L, D) -> mu + delta (clipped into ``box``), repeated ``inner_steps`` times."""
        def step(m):
            m = m + self.delta(m, cond, t, var)
            if self.box is not None:
                m = jnp.clip(m, jnp.asarray(self.box[0], m.dtype), jnp.asarray(self.box[1], m.dtype))
            return m

        def run(m):
            if self.inner_steps == 1:
                return step(m)
            return jax.lax.fori_loop(0, self.inner_steps, lambda _, x: step(x), m)

        if self.t_max is None:
            return run(mu)
        return jax.lax.cond(jnp.asarray(t) <= self.t_max, run, lambda m: m, mu)


def apply_guides(guides: tuple[Guide, ...], mu: jax.Array, cond: Any, t: jax.Array, var: jax.Array) -> jax.Array:
    """Apply guides in order to the posterior mean.

    Args:
      guides: tuple of :class:`Guide` (empty = no guidance).
      mu: (B, L, D) posterior mean.
      cond: batched conditioning pytree (leading axis B on every leaf).
      t: scalar int32 timestep of this reverse step.
      var: scalar posterior variance of this step (used by mode "normal").

    Returns:
      (B, L, D) guided mean.
    """
    t = jnp.asarray(t, jnp.int32)
    var = jnp.asarray(var)
    for guide in guides:
        if not isinstance(guide, Guide):
            raise ValueError(f"guides: expected a tuple of Guide, got an element of type {type(guide).__name__}")
        mu = guide.apply(mu, cond, t, var)
    return mu
