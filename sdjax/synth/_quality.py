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
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sdjax.data.sdf import sdf_value
from sdjax.robots import fk, link_points, qpos33_to_pose
from sdjax.synth._energy import SynthHand, SynthObject, _safe_norm, collision_terms

SQUEEZE_RADIUS_M = 0.005  # the test squeezes the links within this distance of the object


def feature_names(sh: SynthHand) -> tuple[str, ...]:
    """Names of the :func:`grasp_features` entries for this hand."""
    return (tuple(f"d_{n}" for n in sh.kin.link_names)
            + ("depth_max", "inside_2mm", "inside_5mm", "inside_10mm", "near_links", "thumb_near", "fc_force",
               "fc_torque", "pen_obj", "spen"))


def grasp_features(sh: SynthHand, obj: SynthObject, qpos: jax.Array) -> jax.Array:
    """(F,) features (module docstring) of one grasp ``qpos`` (33,) in the object's frame; differentiable."""
    if qpos.shape != (33,):
        raise ValueError(f"qpos: expected (33,), got {qpos.shape}")
    t, R, q = qpos33_to_pose(qpos)
    pos, rot = fk(sh.kin, t, R, q)
    hp, _ = link_points(sh.kin, pos, rot)
    d, g = jax.vmap(jax.value_and_grad(lambda p: sdf_value(obj.sdf, p)))(hp)  # (P,), (P, 3): outward gradient
    L = pos.shape[0]
    d_link = jax.ops.segment_min(d, sh.kin.point_link, num_segments=L)  # links without points: +inf
    d_link = jnp.clip(jnp.where(jnp.isfinite(d_link), d_link, 0.03), -0.03, 0.03) / 0.01
    depth = jnp.maximum(-jnp.min(d), 0.0) / 0.01
    inside = [jnp.mean((d < -m).astype(d.dtype)) for m in (0.002, 0.005, 0.01)]
    near_pt = (d < SQUEEZE_RADIUS_M).astype(d.dtype)
    is_contact_link = jnp.zeros(L, d.dtype).at[sh.contact_link].set(1.0)
    # links without points: segment_max gives -inf, so clamp to 0 before masking
    link_near = jnp.maximum(jax.ops.segment_max(near_pt, sh.kin.point_link, num_segments=L), 0.0) * is_contact_link
    thumb_links = jnp.zeros(L, d.dtype).at[sh.contact_link].max(sh.contact_thumb)
    thumb_near = jnp.max(link_near * thumb_links)
    n_in = -g / _safe_norm(g)[:, None] * near_pt[:, None]  # unit pushes into the object at the near points
    count = jnp.maximum(jnp.sum(near_pt), 1.0)
    f = _safe_norm(jnp.sum(n_in, axis=0)) / count
    tau = _safe_norm(jnp.sum(jnp.cross(hp - obj.centre, n_in), axis=0)) / count / 0.1
    c = collision_terms(sh, obj, pos, rot, q)
    return jnp.concatenate([d_link, jnp.stack([depth, *inside, jnp.sum(link_near) / 10.0, thumb_near, f, tau,
                                               c["pen_obj"] * 100.0, c["spen"] * 100.0])])


@jax.jit
def _features_jit(sh, objs, obj_index, qpos):
    def one(i, x):
        return grasp_features(sh, jax.tree_util.tree_map(lambda a: a[i], objs), x)

    return jax.vmap(one)(obj_index, qpos)


def batch_features(sh: SynthHand, objs: SynthObject, obj_index, qpos) -> jax.Array:
    """(G, F) features of grasps ``qpos`` (G, 33) on stacked objects ``objs`` (``stack_objects``), object
    ``obj_index`` (G,) each; one jitted call."""
    qpos = jnp.asarray(qpos, jnp.float32)
    if qpos.ndim != 2 or qpos.shape[1] != 33:
        raise ValueError(f"qpos: expected (G, 33), got {qpos.shape}")
    return _features_jit(sh, objs, jnp.asarray(obj_index, jnp.int32), qpos)
