"""Palm-facing initialisation and annealed MALA-style optimisation of the grasp energy (jit + vmap, one lax.scan).

The optimiser follows DexGraspNet's annealing: each step proposes x' = x - s_i * g / (sqrt(v) + eps) (RMSProp-
scaled gradient step), re-draws each contact index with probability ``switch_prob``, and accepts the proposal with
probability min(1, exp((E - E') / T_i)); T_i and s_i decay geometrically. The RMSProp second moment v starts at g0^2
and is updated every step (accepted or not), so the first step moves each coordinate by about ``step_size``. Every grasp has its own key stream, so
results are deterministic per seed and independent of the batch composition.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from sdjax.geometry.rotations import axis_angle_to_matrix
from sdjax.robots import pose_to_qpos33, qpos33_to_pose
from sdjax.synth._closing import close_fingers
from sdjax.synth._energy import EnergyWeights, SynthHand, SynthObject, grasp_energy


@struct.dataclass
class SynthConfig:
    """Optimiser settings (static: changing one recompiles).

    Attributes:
      num_steps: annealing steps.
      num_contacts: contact points per grasp (K).
      step_size: initial RMSProp-normalised step, per coordinate (m / rad / 6-D units).
      step_decay, step_period: s_i = step_size * step_decay ** (i // step_period).
      temperature, temp_decay, temp_period: T_i = temperature * temp_decay ** (i // temp_period).
      switch_prob: probability of re-drawing each contact index per step.
      rms_decay: RMSProp EMA factor.
      dist_min, dist_max: initial palm distance beyond the object (see ``init_distance``), m.
      init_distance: what the palm's initial distance is measured from: ``"radius"``, the object's bounding sphere
        (the palm starts ``radius + U[dist_min, dist_max]`` from the centre in every direction, so along the short
        axes of an elongated object it starts far off the surface), or ``"support"``, the supporting plane of the
        object's points in the approach direction (``h(u) = max_p (p - centre) . u``, the convex hull's distance).
      roll_jitter: initial random roll about the approach axis, rad (uniform in [-roll_jitter, roll_jitter]).
      init_roll: ``"uniform"``: the roll is only the jitter above (with ``roll_jitter = pi``, uniform); or
        ``"aligned"``: before the jitter the hand is turned so that its fingers curl along the object's thinnest
        extent across the approach (the minor axis of the object's points projected on the plane orthogonal to the
        approach; the hand's across-palm axis goes along the major axis, as a power grasp around a bottle), and the
        thumb side is a coin flip.
      tilt_jitter: initial random tilt of the approach axis, rad.
      joint_open: initial joints at lower + joint_open * (upper - lower) (+- joint_jitter).
      thumb_opposition: contact 0 is always drawn from the thumb's candidates and the others from the rest, so every
        contact set opposes the thumb to the fingers/palm (False: all contacts uniform over all candidates, as
        DexGraspNet). In short runs this is what makes force closure reachable (see docs/data.md).
      close_steps: iterations of kinematic finger closing after the optimisation (``sdjax.synth._closing``; 0: off,
        the grasp is the optimiser's). Each iteration advances every unblocked closing joint by ``close_step`` rad.
      close_step: rad per closing iteration.
      close_margin: m, a link this close to the object surface blocks the joints that carry it.
    """

    num_steps: int = struct.field(pytree_node=False, default=300)
    num_contacts: int = struct.field(pytree_node=False, default=4)
    step_size: float = struct.field(pytree_node=False, default=0.005)
    step_decay: float = struct.field(pytree_node=False, default=0.98)
    step_period: int = struct.field(pytree_node=False, default=50)
    temperature: float = struct.field(pytree_node=False, default=18.0)
    temp_decay: float = struct.field(pytree_node=False, default=0.95)
    temp_period: int = struct.field(pytree_node=False, default=30)
    switch_prob: float = struct.field(pytree_node=False, default=0.5)
    rms_decay: float = struct.field(pytree_node=False, default=0.98)
    dist_min: float = struct.field(pytree_node=False, default=0.0)
    dist_max: float = struct.field(pytree_node=False, default=0.03)
    roll_jitter: float = struct.field(pytree_node=False, default=3.14159)
    tilt_jitter: float = struct.field(pytree_node=False, default=0.3)
    joint_open: float = struct.field(pytree_node=False, default=0.2)
    joint_jitter: float = struct.field(pytree_node=False, default=0.1)
    thumb_opposition: bool = struct.field(pytree_node=False, default=False)
    init_distance: str = struct.field(pytree_node=False, default="radius")
    init_roll: str = struct.field(pytree_node=False, default="uniform")
    close_steps: int = struct.field(pytree_node=False, default=0)
    close_step: float = struct.field(pytree_node=False, default=0.02)
    close_margin: float = struct.field(pytree_node=False, default=0.002)


def _draw_contacts(sh: SynthHand, key: jax.Array, k: int, thumb_opposition: bool) -> jax.Array:
    """(k,) int32 contact candidate indices (uniform; slot 0 on the thumb when ``thumb_opposition``)."""
    C = sh.num_candidates
    if not thumb_opposition:
        return jax.random.randint(key, (k,), 0, C)
    th = sh.contact_thumb > 0.5
    logits = jnp.where(jnp.arange(k)[:, None] == 0, jnp.where(th, 0.0, -jnp.inf), jnp.where(th, -jnp.inf, 0.0))
    return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)


def _rotation_between(a: jax.Array, b: jax.Array) -> jax.Array:
    """Rotation taking unit vector a to unit vector b (robust at a = -b via a perpendicular axis)."""
    c = jnp.cross(a, b)
    s = jnp.linalg.norm(c)
    cos = jnp.dot(a, b)
    perp = jnp.where(jnp.abs(a[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))
    perp = jnp.cross(a, perp)
    axis = jnp.where(s > 1e-6, c / jnp.maximum(s, 1e-12), perp / jnp.linalg.norm(perp))
    ang = jnp.arctan2(s, cos)
    return axis_angle_to_matrix(axis * ang)


def _aligned_rotation(sh: SynthHand, approach: jax.Array, obj: SynthObject) -> jax.Array:
    """Root rotation taking the palm normal to ``approach`` (3,) and the finger axis to the minor axis of the
    object's points projected on the plane orthogonal to ``approach``."""
    p = obj.points - obj.centre
    q = p - (p @ approach)[:, None] * approach
    _, v = jnp.linalg.eigh(q.T @ q)  # ascending; the smallest (~0) is the approach direction itself
    major = v[:, 2]
    minor = jnp.cross(approach, major)
    minor = minor / jnp.maximum(jnp.linalg.norm(minor), 1e-9)
    src = jnp.stack([sh.palm_normal, sh.finger_axis, jnp.cross(sh.palm_normal, sh.finger_axis)], axis=1)
    dst = jnp.stack([approach, minor, jnp.cross(approach, minor)], axis=1)
    return dst @ src.T


def init_grasp(sh: SynthHand, obj: SynthObject, key: jax.Array, cfg: SynthConfig = SynthConfig()) -> jax.Array:
    """One palm-facing initial grasp: (33,) qpos.

    The approach direction u is uniform on the sphere; the palm centre is placed at
    ``centre + u * (r(u) + U[dist_min, dist_max])`` with r(u) the bounding radius or the support distance
    ``max_p (p - centre) . u`` (``cfg.init_distance``), the palm normal is turned to -u (then tilted by up to
    ``tilt_jitter`` and rolled about it by up to ``roll_jitter``), and the joints start mostly open.
    """
    k1, k2, k3, k4, k5, k6 = jax.random.split(key, 6)
    u = jax.random.normal(k1, (3,))
    u = u / jnp.linalg.norm(u)
    lo, hi = sh.kin.lower, sh.kin.upper
    q = lo + (hi - lo) * jnp.clip(cfg.joint_open + cfg.joint_jitter * jax.random.normal(k2, lo.shape), 0.0, 1.0)
    # The palm centre / normal stored in `sh` are those of the open pose (the wrist joints move them slightly).
    roll = jax.random.uniform(k3, (), minval=-cfg.roll_jitter, maxval=cfg.roll_jitter)
    tilt_axis = jax.random.normal(k4, (3,))
    tilt_axis = tilt_axis - jnp.dot(tilt_axis, u) * u
    tilt_axis = tilt_axis / jnp.maximum(jnp.linalg.norm(tilt_axis), 1e-9)
    tilt = jax.random.uniform(k5, (), minval=0.0, maxval=cfg.tilt_jitter)
    approach = axis_angle_to_matrix(tilt_axis * tilt) @ (-u)
    if cfg.init_roll == "aligned":
        k7 = jax.random.fold_in(key, 7)
        roll = roll + jnp.pi * jax.random.bernoulli(k7).astype(roll.dtype)
        R = _aligned_rotation(sh, approach, obj) @ axis_angle_to_matrix(sh.palm_normal * roll)
    elif cfg.init_roll == "uniform":
        R = _rotation_between(sh.palm_normal, approach) @ axis_angle_to_matrix(sh.palm_normal * roll)
    else:
        raise ValueError(f"init_roll: expected 'uniform' or 'aligned', got {cfg.init_roll!r}")
    dist = jax.random.uniform(k6, (), minval=cfg.dist_min, maxval=cfg.dist_max)
    if cfg.init_distance == "support":
        reach = jnp.max((obj.points - obj.centre) @ u)
    elif cfg.init_distance == "radius":
        reach = obj.radius
    else:
        raise ValueError(f"init_distance: expected 'radius' or 'support', got {cfg.init_distance!r}")
    target = obj.centre + u * (reach + dist)
    t = target - R @ sh.palm_centre
    return pose_to_qpos33(t, R, q)


@struct.dataclass
class SynthResult:
    """Per-grasp optimisation output (leading batch axis when vmapped).

    Attributes:
      qpos: (33,) final grasp, 6-D part re-orthonormalised.
      contact_idx: (K,) final contact candidates.
      energy: () final energy.
      energy_init: () energy of the initial grasp.
      accept_rate: () fraction of accepted proposals.
    """

    qpos: jax.Array
    contact_idx: jax.Array
    energy: jax.Array
    energy_init: jax.Array
    accept_rate: jax.Array


def optimize_grasp(
    sh: SynthHand,
    obj: SynthObject,
    qpos0: jax.Array,
    key: jax.Array,
    cfg: SynthConfig = SynthConfig(),
    weights: EnergyWeights = EnergyWeights(),
) -> SynthResult:
    """Annealed optimisation of one grasp from ``qpos0`` (33,); see the module docstring."""
    kc, kloop = jax.random.split(key)
    c0 = _draw_contacts(sh, kc, cfg.num_contacts, cfg.thumb_opposition)
    vg = jax.value_and_grad(lambda x, c: grasp_energy(sh, obj, x, c, weights))
    e0, g0 = vg(qpos0, c0)

    def step(state, inp):
        x, c, e, g, v, acc = state
        i, k = inp
        ks, kr, ka = jax.random.split(k, 3)
        s = cfg.step_size * cfg.step_decay ** (i // cfg.step_period)
        T = cfg.temperature * cfg.temp_decay ** (i // cfg.temp_period)
        v_new = cfg.rms_decay * v + (1 - cfg.rms_decay) * g * g
        x_new = x - s * g / (jnp.sqrt(v_new) + 1e-6)
        switch = jax.random.bernoulli(ks, cfg.switch_prob, c.shape)
        c_new = jnp.where(switch, _draw_contacts(sh, kr, cfg.num_contacts, cfg.thumb_opposition), c)
        e_new, g_new = vg(x_new, c_new)
        ok = jnp.isfinite(e_new)
        # A non-finite current energy (bad start) accepts any finite proposal instead of sticking forever.
        accept = ok & ((jax.random.uniform(ka) < jnp.exp(jnp.minimum((e - e_new) / T, 0.0))) | ~jnp.isfinite(e))
        sel = lambda a, b: jnp.where(accept, a, b)  # noqa: E731
        # v tracks the gradient scale at the current x, so it is updated whether or not the proposal is accepted
        # (updating it only on acceptance froze v, and with it an oversized step, after a rejection).
        return (sel(x_new, x), sel(c_new, c), sel(e_new, e), sel(g_new, g), v_new, acc + accept), None

    keys = jax.random.split(kloop, cfg.num_steps)
    # v starts at g0^2 (not 0): with v = 0 the first RMSProp steps are 1 / sqrt(1 - rms_decay) = 7x step_size.
    init = (qpos0, c0, e0, g0, g0 * g0, jnp.zeros((), jnp.int32))
    (x, c, e, _, _, acc), _ = jax.lax.scan(step, init, (jnp.arange(cfg.num_steps), keys))
    t, R, q = qpos33_to_pose(x)
    return SynthResult(
        qpos=pose_to_qpos33(t, R, q), contact_idx=c, energy=e, energy_init=e0, accept_rate=acc / cfg.num_steps
    )


def synthesize(
    sh: SynthHand,
    obj: SynthObject,
    key: jax.Array,
    batch: int,
    cfg: SynthConfig = SynthConfig(),
    weights: EnergyWeights = EnergyWeights(),
) -> SynthResult:
    """Initialise and optimise ``batch`` grasps on one object under one jit (vmap over per-grasp keys).

    Grasp b uses ``jax.random.fold_in(key, b)``, so grasp b is the same whatever the batch size.
    """
    keys = jax.vmap(lambda b: jax.random.fold_in(key, b))(jnp.arange(batch))
    return _synthesize_jit(sh, obj, keys, cfg, weights)


def _grasp_from_key(sh, obj, k, cfg, weights) -> SynthResult:
    """One grasp from its key: palm-facing initialisation, the annealed optimisation, then (``cfg.close_steps``)
    finger closing, after which ``energy`` is that of the closed grasp with the final contacts."""
    ki, ko = jax.random.split(k)
    res = optimize_grasp(sh, obj, init_grasp(sh, obj, ki, cfg), ko, cfg, weights)
    if cfg.close_steps <= 0:
        return res
    q = close_fingers(sh.kin, sh.close_joint, sh.carried, obj.sdf, res.qpos, steps=cfg.close_steps,
                      step=cfg.close_step, margin=cfg.close_margin)
    return res.replace(qpos=q, energy=grasp_energy(sh, obj, q, res.contact_idx, weights))


@jax.jit
def _synthesize_jit(sh, obj, keys, cfg, weights):
    return jax.vmap(lambda k: _grasp_from_key(sh, obj, k, cfg, weights))(keys)


def stack_objects(objs) -> SynthObject:
    """Stack ``SynthObject`` s of equal shapes (same point count and SDF grid size) along a new leading axis."""
    objs = list(objs)
    shapes = {tuple(a.shape for a in jax.tree_util.tree_leaves(o)) for o in objs}
    if len(shapes) != 1:
        raise ValueError(f"objects: expected equal point counts and SDF grid shapes, got {len(shapes)} layouts")
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *objs)


def synthesize_rows(
    sh: SynthHand,
    objs: SynthObject,
    obj_idx: jax.Array,
    keys: jax.Array,
    cfg: SynthConfig = SynthConfig(),
    weights: EnergyWeights = EnergyWeights(),
) -> SynthResult:
    """Optimise one grasp per row for rows of several objects under one jit (one compile per row count).

    Args:
      sh: the hand.
      objs: ``stack_objects`` result, leading axis N objects.
      obj_idx: (B,) int, row -> object.
      keys: (B,) per-row keys; row b gives the same grasp as ``synthesize`` would from the same key.
    Returns:
      SynthResult with leading axis B.
    """
    return _synthesize_rows_jit(sh, objs, jnp.asarray(obj_idx, jnp.int32), keys, cfg, weights)


@jax.jit
def _synthesize_rows_jit(sh, objs, obj_idx, keys, cfg, weights):
    def one(i, k):
        # every leaf of row i's object, except the SDF stack, which the lookup reads through ``layer`` (no copy)
        obj = jax.tree_util.tree_map(lambda a: a[i], objs.replace(sdf=None))
        sdf = dataclasses.replace(objs.sdf, origin=objs.sdf.origin[i], spacing=objs.sdf.spacing[i], layer=i)
        return _grasp_from_key(sh, obj.replace(sdf=sdf), k, cfg, weights)

    return jax.vmap(one)(obj_idx, keys)
