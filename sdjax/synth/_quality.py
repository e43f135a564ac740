"""Geometric features of a grasp that bear on whether it survives the physics test's squeeze.

The ``scenediffuser`` test first squeezes: every finger joint that moves a hand point lying within 5 mm of the object
is driven 0.5 rad further in, then the object is pushed. Almost every sampled grasp that fails lets go during that
squeeze (``sdjax.sim.failure_phases``; docs/results_grasp.md). Whether it holds depends on which links touch, how
deep they sit and whether their pushes cancel. :func:`grasp_features` measures that from the hand's surface points
and the object's SDF, with no simulation, so it can rank or filter grasps cheaply (``sdjax.synth.GraspScorer``)
and be differentiated.

Features of one grasp (named by :func:`feature_names`, in this order):

  * ``d_<link>``: signed distance of each link's nearest surface point to the object, clipped to [-30, 30] mm and
    divided by 10 mm (30 mm for a link without surface points);
  * ``depth_max``: the hand's deepest point inside the object, mm / 10;
  * ``inside_2mm``, ``inside_5mm``, ``inside_10mm``: the fraction of hand surface points more than 2 / 5 / 10 mm
    inside;
  * ``near_links``: the number of contact links within 5 mm (the links the squeeze drives), / 10;
  * ``thumb_near``: 1 when a thumb link is within 5 mm;
  * ``fc_force``, ``fc_torque``: the net force and torque (about the centre of mass, / 0.1 m) of unit forces
    along the object's inward normal at every hand point within 5 mm, divided by the number of those points: 0 for
    contacts that cancel, 1 for contacts that all push one way;
  * ``pen_obj``: object points inside the hand's sphere proxies, summed depth in cm;
  * ``spen``: self-penetration of the sphere proxies, cm.

With ``squeeze=True`` six more (``SQUEEZE_FEATURES``) look at the pose the test's squeeze drives the fingers to: the
sign step of 0.5 rad on every finger joint (not the two wrist joints, the first two of the 24) that moves a hand
point within 5 mm of the object along its hand-surface normal (``s_j = sum_i n_i . dp_i/dq_j``, the rule of
``sdjax.sim``), clipped to the joint limits. At that target the hand points sink into the object; with PD position
control their depth stands for the force they press with, so:

  * ``sq_press``: summed depth of the hand points inside the object at the target, m (a pressing force scale);
  * ``sq_balance``: |sum of depth x inward normal| / summed depth (0: the squeeze's pushes cancel and the object
    stays; 1: they all push one way and squeeze it out);
  * ``sq_torque``: the same for the torque about the centre of mass, / 0.1 m;
  * ``sq_links``: contact links pressing more than 1 mm deep at the target, / 10;
  * ``sq_thumb``: 1 when a thumb link presses more than 1 mm deep;
  * ``sq_depth``: the deepest point at the target, mm / 10.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from sdjax.data.sdf import sdf_value
from sdjax.robots import fk, link_points, qpos33_to_pose
from sdjax.synth._energy import SynthHand, SynthObject, _safe_norm, collision_terms

SQUEEZE_RADIUS_M = 0.005  # the test squeezes the links within this distance of the object
SQUEEZE_DELTA_RAD = 0.5  # and drives each of their finger joints this far
PRESS_MIN_M = 0.001  # a link presses at the squeeze target when it sinks deeper than this
SQUEEZE_FEATURES = ("sq_press", "sq_balance", "sq_torque", "sq_links", "sq_thumb", "sq_depth")


def feature_names(sh: SynthHand, squeeze: bool = False) -> tuple[str, ...]:
    """Names of the :func:`grasp_features` entries for this hand (``squeeze``: with ``SQUEEZE_FEATURES``)."""
    return (tuple(f"d_{n}" for n in sh.kin.link_names)
            + ("depth_max", "inside_2mm", "inside_5mm", "inside_10mm", "near_links", "thumb_near", "fc_force",
               "fc_torque", "pen_obj", "spen") + (SQUEEZE_FEATURES if squeeze else ()))


def uses_squeeze(names) -> bool:
    """Whether a scorer's ``feature_names`` include the squeeze-target features."""
    return any(str(n) in SQUEEZE_FEATURES for n in names)


def _sdf_and_gradient(obj: SynthObject, pts: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(P,) signed distance and (P, 3) outward SDF gradient at hand points ``pts`` (P, 3)."""
    return jax.vmap(jax.value_and_grad(lambda p: sdf_value(obj.sdf, p)))(pts)


def _link_max(sh: SynthHand, v: jax.Array, num_links: int) -> jax.Array:
    """(L,) max of the per-point values ``v`` (P,) >= 0 over each link's points (0 for links without points, where
    segment_max gives -inf)."""
    return jnp.maximum(jax.ops.segment_max(v, sh.kin.point_link, num_segments=num_links), 0.0)


def _net_push(pts: jax.Array, push: jax.Array, centre: jax.Array) -> tuple[jax.Array, jax.Array]:
    """|sum of the pushes ``push`` (P, 3) at ``pts`` (P, 3)| and |sum of their torques about ``centre``|."""
    return (_safe_norm(jnp.sum(push, axis=0)),
            _safe_norm(jnp.sum(jnp.cross(pts - centre, push), axis=0)))


def _squeeze_features(sh: SynthHand, obj: SynthObject, t, R, q, hn, near_pt, thumb_links, is_contact_link):
    """(6,) ``SQUEEZE_FEATURES`` of one grasp (module docstring); ``hn`` (P, 3) hand-surface normals at q,
    ``near_pt`` (P,) 1 for the points the squeeze rule counts (within its radius of the surface)."""
    def along_normals(qq):
        pos, rot = fk(sh.kin, t, R, qq)
        p, _ = link_points(sh.kin, pos, rot)
        return jnp.sum(near_pt[:, None] * jax.lax.stop_gradient(hn) * p)

    s = jax.grad(along_normals)(q)
    finger = jnp.ones_like(q).at[:2].set(0.0)  # the 24 MultiDex joints start with the wrist's WRJ2, WRJ1
    target = jnp.clip(q + SQUEEZE_DELTA_RAD * s / (jnp.abs(s) + 1e-8) * finger, sh.kin.lower, sh.kin.upper)
    pos, rot = fk(sh.kin, t, R, target)
    p, _ = link_points(sh.kin, pos, rot)
    d, g = _sdf_and_gradient(obj, p)
    press = jnp.maximum(-d, 0.0)
    n_in = -g / _safe_norm(g)[:, None]
    total = jnp.sum(press)
    pressed = total > 1e-7  # nothing presses: no push to balance (0, not the norm of a zero vector over a floor)
    denom = jnp.where(pressed, total, 1.0)
    force, torque = _net_push(p, press[:, None] * n_in, obj.centre)
    balance = jnp.where(pressed, force / denom, 0.0)
    torque = jnp.where(pressed, torque / denom / 0.1, 0.0)
    link_press = _link_max(sh, press, pos.shape[0])
    pressing = (link_press > PRESS_MIN_M).astype(press.dtype) * is_contact_link
    return jnp.stack([total, balance, torque, jnp.sum(pressing) / 10.0, jnp.max(pressing * thumb_links),
                      jnp.max(press) / 0.01])


def grasp_features(sh: SynthHand, obj: SynthObject, qpos: jax.Array, squeeze: bool = False) -> jax.Array:
    """(F,) features (module docstring) of one grasp ``qpos`` (33,) in the object's frame; differentiable.
    ``squeeze`` (static): append the squeeze-target features."""
    if qpos.shape != (33,):
        raise ValueError(f"qpos: expected (33,), got {qpos.shape}")
    t, R, q = qpos33_to_pose(qpos)
    pos, rot = fk(sh.kin, t, R, q)
    hp, hn = link_points(sh.kin, pos, rot)
    d, g = _sdf_and_gradient(obj, hp)
    L = pos.shape[0]
    d_link = jax.ops.segment_min(d, sh.kin.point_link, num_segments=L)  # links without points: +inf
    d_link = jnp.clip(jnp.where(jnp.isfinite(d_link), d_link, 0.03), -0.03, 0.03) / 0.01
    depth = jnp.maximum(-jnp.min(d), 0.0) / 0.01
    inside = [jnp.mean((d < -m).astype(d.dtype)) for m in (0.002, 0.005, 0.01)]
    near_pt = (d < SQUEEZE_RADIUS_M).astype(d.dtype)
    is_contact_link = jnp.zeros(L, d.dtype).at[sh.contact_link].set(1.0)
    link_near = _link_max(sh, near_pt, L) * is_contact_link
    thumb_links = jnp.zeros(L, d.dtype).at[sh.contact_link].max(sh.contact_thumb)
    thumb_near = jnp.max(link_near * thumb_links)
    n_in = -g / _safe_norm(g)[:, None] * near_pt[:, None]  # unit pushes into the object at the near points
    count = jnp.maximum(jnp.sum(near_pt), 1.0)
    f, tau = _net_push(hp, n_in, obj.centre)
    f, tau = f / count, tau / count / 0.1
    c = collision_terms(sh, obj, pos, rot, q)
    out = [d_link, jnp.stack([depth, *inside, jnp.sum(link_near) / 10.0, thumb_near, f, tau,
                              c["pen_obj"] * 100.0, c["spen"] * 100.0])]
    if squeeze:
        # the test's contact set: hand points within the radius of the surface on either side (sdjax.sim)
        touching = (jnp.abs(d) < SQUEEZE_RADIUS_M).astype(d.dtype)
        out.append(_squeeze_features(sh, obj, t, R, q, hn, touching, thumb_links, is_contact_link))
    return jnp.concatenate(out)


@functools.partial(jax.jit, static_argnames=("squeeze",))
def _features_jit(sh, objs, obj_index, qpos, squeeze):
    def one(i, x):
        return grasp_features(sh, jax.tree_util.tree_map(lambda a: a[i], objs), x, squeeze)

    return jax.vmap(one)(obj_index, qpos)


def batch_features(sh: SynthHand, objs: SynthObject, obj_index, qpos, squeeze: bool = False) -> jax.Array:
    """(G, F) features of grasps ``qpos`` (G, 33) on stacked objects ``objs`` (``stack_objects``), object
    ``obj_index`` (G,) each; one jitted call. ``squeeze``: with the squeeze-target features."""
    qpos = jnp.asarray(qpos, jnp.float32)
    if qpos.ndim != 2 or qpos.shape[1] != 33:
        raise ValueError(f"qpos: expected (G, 33), got {qpos.shape}")
    return _features_jit(sh, objs, jnp.asarray(obj_index, jnp.int32), qpos, squeeze=bool(squeeze))
