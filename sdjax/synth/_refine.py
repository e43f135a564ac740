"""Test-time refinement of given grasps: a short, deterministic descent of a contact energy from each grasp.

A generative model reproduces grasps only up to some error, and the physics test is sensitive to errors of a few
millimetres: validated training grasps perturbed by 2 mm / 0.05 rad pass again only about half the time
(``evals/grasp_data_robustness.py``), and the test squeezes only fingers within 5 mm of the object. Refinement moves
each grasp a little, keeping what it intends:

  * the **contact links** are those of its finger phalanges and palm whose nearest contact candidate lies within
    ``attract_mm`` of the object surface in the grasp as given (x0); they are fixed for the whole descent;
  * the energy, per grasp, over the translation t (m) and the 24 joints q (rad) (the hand's rotation is the
    sample's and is not changed), is

      E(x) = w_dis sum_{l contact link} max(min_{c on l} sdf(p_c), 0)      (touch the surface, m)
           + w_pen (E_pen_hand + E_pen_obj)                                   (beyond ``pen_tolerance_mm``, m)
           + w_spen E_spen + w_joint E_joint                                  (as ``sdjax.synth._energy``)
           + w_anchor (|t - t0|^2 / s_t^2 + |q - q0|^2 / s_q^2)                (stay near the grasp as given)
           + w_fc E_fc / n_c                                                  (optional, off by default)
           - w_score logit(grasp_features(x))                                 (optional: a GraspScorer)

    with E_fc the relaxed force closure of ``sdjax.synth._energy.force_closure_energy`` over the n_c contact
    candidates of the contact links (unit normal forces along the SDF gradient): the net wrench a squeeze of those
    links would put on the object.

    The contact term only pulls (a link already touching or inside is left to the penetration term), and the
    penetration terms count only depth beyond a tolerance: the physics test's squeeze grips through shallow
    contact, and grasps that pass it typically sit a few millimetres deep in the object's mesh (the shipped
    dataset's validated grasps: median max depth 4.1 mm, docs/data.md), so pushing every point out of the mesh
    loosens good grasps;
  * ``steps`` RMSProp-normalised gradient steps of ``step_trans_mm`` (translation) and ``step_joint_rad`` (joints),
    decayed geometrically to ``final_fraction`` of that, then the joints are clipped to their limits;
  * optionally (``close_steps`` > 0) the kinematic finger closing of ``sdjax.synth._closing`` afterwards.

No randomness, so the same grasps refine the same way. Everything is per grasp (``vmap`` over a batch, one jit).
Measured effect (docs/results_grasp.md, "What limits the success rate"): on the samples of a trained model it raises
the physics success rate; on grasps that already pass it loses some.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from sdjax.data.sdf import sdf_value
from sdjax.robots import fk, pose_to_qpos33, qpos33_to_pose
from sdjax.synth._closing import close_fingers
from sdjax.synth._quality import grasp_features
from sdjax.synth._energy import (
    SynthHand,
    SynthObject,
    _safe_norm,
    collision_terms,
    contact_points,
    force_closure_energy,
)


@struct.dataclass
class RefineConfig:
    """Refinement settings (static: changing one recompiles).

    Attributes:
      steps: gradient steps (0: no descent; closing alone if ``close_steps`` > 0).
      step_trans_mm: first RMSProp-normalised step of each translation coordinate, mm.
      step_joint_rad: first RMSProp-normalised step of each joint, rad.
      final_fraction: the step decays geometrically to this fraction of the first at the last step.
      attract_mm: a contact link whose nearest candidate is within this distance of the surface at x0 is pulled
        onto it, mm.
      w_dis, w_pen, w_spen, w_joint: term weights (those of ``EnergyWeights``).
      pen_tolerance_mm: hand-into-object and object-into-hand depth that costs nothing, mm.
      refine_translation: False: only the joints move (the hand's root stays where it was sampled).
      w_anchor: weight of the distance to the given grasp, in units of ``anchor_mm`` / ``anchor_rad``.
      anchor_mm, anchor_rad: the translation / joint displacement that costs ``w_anchor``.
      w_fc: weight of the per-contact force-closure term (0: off).
      w_score: weight of a learned scorer's logit (``sdjax.synth.GraspScorer``, passed to ``refine_grasps``);
        the descent raises the predicted chance of passing (0: off).
      close_steps, close_step, close_margin: kinematic finger closing afterwards (``sdjax.synth._closing``).
    """

    steps: int = struct.field(pytree_node=False, default=60)
    step_trans_mm: float = struct.field(pytree_node=False, default=0.5)
    step_joint_rad: float = struct.field(pytree_node=False, default=0.01)
    final_fraction: float = struct.field(pytree_node=False, default=0.1)
    attract_mm: float = struct.field(pytree_node=False, default=10.0)
    w_dis: float = struct.field(pytree_node=False, default=100.0)
    w_pen: float = struct.field(pytree_node=False, default=100.0)
    w_spen: float = struct.field(pytree_node=False, default=10.0)
    w_joint: float = struct.field(pytree_node=False, default=1.0)
    pen_tolerance_mm: float = struct.field(pytree_node=False, default=4.0)
    refine_translation: bool = struct.field(pytree_node=False, default=True)
    w_anchor: float = struct.field(pytree_node=False, default=0.1)
    anchor_mm: float = struct.field(pytree_node=False, default=5.0)
    anchor_rad: float = struct.field(pytree_node=False, default=0.1)
    w_fc: float = struct.field(pytree_node=False, default=0.0)
    w_score: float = struct.field(pytree_node=False, default=0.0)
    close_steps: int = struct.field(pytree_node=False, default=0)
    close_step: float = struct.field(pytree_node=False, default=0.02)
    close_margin: float = struct.field(pytree_node=False, default=0.002)

    @property
    def active(self) -> bool:
        return self.steps > 0 or self.close_steps > 0


def _link_contact_distance(sh: SynthHand, obj: SynthObject, pos: jax.Array, rot: jax.Array,
                           ) -> tuple[jax.Array, jax.Array]:
    """(L,) signed distance of each link's nearest contact candidate to the surface, m (+inf for links without
    candidates), and the (C, 3) candidate positions it was taken over."""
    cp = contact_points(sh, pos, rot)
    d = jax.vmap(lambda p: sdf_value(obj.sdf, p))(cp)
    return jax.ops.segment_min(d, sh.contact_link, num_segments=pos.shape[0]), cp


def refine_energy(sh: SynthHand, obj: SynthObject, t: jax.Array, q: jax.Array, R: jax.Array, contact: jax.Array,
                  t0: jax.Array, q0: jax.Array, cfg: RefineConfig, scorer=None) -> jax.Array:
    """E(t, q) of one grasp (module docstring); ``contact`` (L,) 1 for the links pulled onto the surface;
    ``scorer``: the ``GraspScorer`` of the ``w_score`` term (needed when ``cfg.w_score`` > 0)."""
    pos, rot = fk(sh.kin, t, R, q)
    dl, cp = _link_contact_distance(sh, obj, pos, rot)
    dis = jnp.sum(contact * jax.nn.relu(jnp.where(contact > 0, dl, 0.0)))  # where: links without candidates: +inf
    c = collision_terms(sh, obj, pos, rot, q, tolerance=1e-3 * cfg.pen_tolerance_mm)
    anchor = (jnp.sum((t - t0) ** 2) / (1e-3 * cfg.anchor_mm) ** 2 + jnp.sum((q - q0) ** 2) / cfg.anchor_rad ** 2)
    e = (cfg.w_dis * dis + cfg.w_pen * (c["pen_hand"] + c["pen_obj"]) + cfg.w_spen * c["spen"]
         + cfg.w_joint * c["joint"] + cfg.w_anchor * anchor)
    if cfg.w_fc > 0:  # static: the term is not traced when off
        g = jax.vmap(jax.grad(lambda p: sdf_value(obj.sdf, p)))(cp)
        m = contact[sh.contact_link]
        fc = force_closure_energy(cp, g / _safe_norm(g)[:, None], obj.centre, forces=m)
        e = e + cfg.w_fc * fc / jnp.maximum(jnp.sum(m), 1.0)
    if cfg.w_score > 0:
        if scorer is None:
            raise ValueError("RefineConfig.w_score > 0 needs a scorer: pass scorer=load_scorer(path) to refine_grasps "
                             "or refine_grasp")
        e = e - cfg.w_score * scorer.logit(grasp_features(sh, obj, pose_to_qpos33(t, R, q), scorer.squeeze))
    return e


def refine_grasp(sh: SynthHand, obj: SynthObject, qpos: jax.Array, cfg: RefineConfig = RefineConfig(),
                 scorer=None) -> jax.Array:
    """Refine one grasp (33,) in the object's frame; returns the refined (33,) (same rotation). ``scorer``: the
    ``GraspScorer`` of ``cfg.w_score``."""
    if qpos.shape != (33,):
        raise ValueError(f"qpos: expected (33,), got {qpos.shape}")
    t0, R, q0 = qpos33_to_pose(qpos)
    t, q = t0, q0
    if cfg.steps > 0:
        pos, rot = fk(sh.kin, t0, R, q0)
        contact = (_link_contact_distance(sh, obj, pos, rot)[0] < 1e-3 * cfg.attract_mm).astype(t0.dtype)
        grad = jax.grad(lambda y: refine_energy(sh, obj, y[:3], y[3:], R, contact, t0, q0, cfg, scorer))
        base = jnp.concatenate([jnp.full(3, 1e-3 * cfg.step_trans_mm * float(cfg.refine_translation)),
                                jnp.full(q0.shape, cfg.step_joint_rad)])
        decay = cfg.final_fraction ** (1.0 / max(cfg.steps - 1, 1))

        def step(state, i):
            y, v = state
            g = grad(y)
            v = 0.9 * v + 0.1 * g * g
            v_hat = v / (1.0 - 0.9 ** (i + 1.0))  # bias-corrected, so the first step is the full step
            y = y - base * decay ** i * g / (jnp.sqrt(v_hat) + 1e-12)
            return (y, v), None

        y0 = jnp.concatenate([t0, q0])
        (y, _), _ = jax.lax.scan(step, (y0, jnp.zeros_like(y0)), jnp.arange(cfg.steps, dtype=t0.dtype))
        t, q = y[:3], jnp.clip(y[3:], sh.kin.lower, sh.kin.upper)
    out = pose_to_qpos33(t, R, q)
    if cfg.close_steps > 0:
        out = close_fingers(sh.kin, sh.close_joint, sh.carried, obj.sdf, out, steps=cfg.close_steps,
                            step=cfg.close_step, margin=cfg.close_margin)
    return out


@jax.jit
def _refine_jit(sh, objs, obj_index, qpos, cfg, scorer):
    def one(i, x):
        return refine_grasp(sh, jax.tree_util.tree_map(lambda a: a[i], objs), x, cfg, scorer)

    return jax.vmap(one)(obj_index, qpos)


def refine_grasps(sh: SynthHand, objs: SynthObject, obj_index: jax.Array, qpos: jax.Array,
                  cfg: RefineConfig = RefineConfig(), scorer=None) -> jax.Array:
    """Refine a batch of grasps under one jit.

    Args:
      sh: the synthesizer's hand (``build_synth_hand``).
      objs: objects stacked on a leading axis (``stack_objects``), each in its own frame.
      obj_index: (G,) int object of each grasp.
      qpos: (G, 33) grasps in their objects' frames.
      cfg: settings.
      scorer: a ``GraspScorer`` whose logit the descent raises (``cfg.w_score`` > 0), else None.
    Returns:
      (G, 33) refined grasps (``qpos`` itself when ``cfg`` does nothing).
    """
    qpos = jnp.asarray(qpos, jnp.float32)
    if qpos.ndim != 2 or qpos.shape[1] != 33:
        raise ValueError(f"qpos: expected (G, 33), got {qpos.shape}")
    if not cfg.active:
        return qpos
    return _refine_jit(sh, objs, jnp.asarray(obj_index, jnp.int32), qpos, cfg, scorer)
