"""Test-time grasp refinement (``sdjax.synth._refine``): a hovering palm is pulled onto the surface, a sunk palm
pushed out of it, links far from the object are left alone, the rotation is kept, the batched call equals the
per-grasp one, and the energy's gradient matches finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.data.primitives import make_primitive
from sdjax.data.sdf import sdf_value
from sdjax.data.sim_object import build_sim_object
from sdjax.robots import fk, link_points, load_hand, pose_to_qpos33, qpos33_to_pose
from sdjax.synth import RefineConfig, build_synth_hand, refine_energy, refine_grasp, refine_grasps, synth_object
from sdjax.synth import stack_objects
from sdjax.synth._optimize import _rotation_between
from sdjax.synth._refine import _link_contact_distance

HALF = 0.03  # cube_medium: 6 cm


@pytest.fixture(scope="module")
def setup():
    hand = load_hand("shadowhand", points_per_link=16)
    obj = build_sim_object(make_primitive("cube_medium"), "cube_medium")
    return hand, build_synth_hand(hand), synth_object(obj, n_points=128)


def _facing(sh, gap):
    """Palm centre ``gap`` m off the cube's +x face (negative: inside), palm facing it, joints at 0 (clipped)."""
    R = _rotation_between(sh.palm_normal, jnp.array([-1.0, 0.0, 0.0]))
    lo, hi = np.asarray(sh.kin.lower), np.asarray(sh.kin.upper)
    q = jnp.asarray(np.clip(np.zeros_like(lo), lo, hi))
    return pose_to_qpos33(jnp.array([HALF + gap, 0.0, 0.0]) - R @ sh.palm_centre, R, q)


def _palm(hand):
    return next(i for i, n in enumerate(hand.link_names) if n.endswith("palm"))


def _palm_at(hand, sh, so, d):
    """The `_facing` grasp moved along x so the palm's nearest contact candidate is ``d`` m off the face (inside
    when negative); the face is flat there, so the distance moves one for one with the palm."""
    ref = _facing(sh, 0.05)
    off = float(_link_dist(sh, so, ref)[_palm(hand)])
    return _facing(sh, 0.05 + d - off)


def _link_dist(sh, so, q33):
    t, R, q = qpos33_to_pose(q33)
    pos, rot = fk(sh.kin, t, R, q)
    return np.asarray(_link_contact_distance(sh, so, pos, rot)[0])


def _max_depth(sh, so, q33):
    t, R, q = qpos33_to_pose(q33)
    pos, rot = fk(sh.kin, t, R, q)
    pts, _ = link_points(sh.kin, pos, rot)
    return float(-jnp.min(jax.vmap(lambda p: sdf_value(so.sdf, p))(pts)))


CFG = RefineConfig(steps=60)
refine = jax.jit(refine_grasp, static_argnums=3)


def test_hovering_palm_is_pulled_onto_the_surface(setup):
    hand, sh, so = setup
    q0 = _palm_at(hand, sh, so, 0.004)
    d0 = _link_dist(sh, so, q0)
    palm = _palm(hand)
    assert 0.002 < d0[palm] < 0.006  # the palm's nearest contact candidate hovers a few mm off the face
    far = np.isfinite(d0) & (d0 > 1e-3 * CFG.attract_mm)
    q1 = refine(sh, so, q0, CFG)
    d1 = _link_dist(sh, so, q1)
    assert abs(d1[palm]) < 0.001, d1[palm]
    assert _max_depth(sh, so, q1) < 1e-3 * CFG.pen_tolerance_mm + 0.001  # onto the surface, not through it
    # the hand's rotation is the sample's; links outside the attraction band are not pulled in
    np.testing.assert_allclose(np.asarray(q1[3:9]), np.asarray(q0[3:9]), atol=1e-6)
    assert far.any() and np.all(d1[far] > 0.5 * 1e-3 * CFG.attract_mm)


def test_sunk_palm_is_pushed_out(setup):
    hand, sh, so = setup
    q0 = _palm_at(hand, sh, so, -0.010)
    tol = 1e-3 * CFG.pen_tolerance_mm
    assert _max_depth(sh, so, q0) > tol + 0.005
    q1 = refine(sh, so, q0, CFG)
    assert _max_depth(sh, so, q1) < tol + 0.0015  # out to the tolerated depth
    q2 = refine(sh, so, q0, RefineConfig(steps=60, pen_tolerance_mm=0.0))
    assert _max_depth(sh, so, q2) < 0.0015
    lo, hi = np.asarray(sh.kin.lower), np.asarray(sh.kin.upper)
    assert np.all(np.asarray(q1[9:]) >= lo - 1e-6) and np.all(np.asarray(q1[9:]) <= hi + 1e-6)


def test_nothing_to_do_and_far_grasps(setup):
    _, sh, so = setup
    q0 = _facing(sh, 0.004)
    objs = stack_objects([so, so])
    np.testing.assert_array_equal(np.asarray(refine_grasps(sh, objs, jnp.zeros(1, int), q0[None],
                                                           RefineConfig(steps=0))), np.asarray(q0[None]))
    # a hand 20 cm away touches nothing: no link is attracted, no penetration, so it stays where it is
    qf = _facing(sh, 0.2)
    np.testing.assert_allclose(np.asarray(refine(sh, so, qf, CFG)), np.asarray(qf), atol=1e-6)


def test_batch_equals_per_grasp_and_is_deterministic(setup):
    hand, sh, so = setup
    obj2 = synth_object(build_sim_object(make_primitive("cylinder_medium"), "cylinder_medium"), n_points=128)
    objs = stack_objects([so, obj2])
    q = jnp.stack([_palm_at(hand, sh, so, 0.004), _palm_at(hand, sh, so, -0.003)])
    idx = jnp.array([0, 1])
    out = np.asarray(refine_grasps(sh, objs, idx, q, CFG))
    np.testing.assert_allclose(out[0], np.asarray(refine(sh, so, q[0], CFG)), atol=1e-5)
    np.testing.assert_allclose(out[1], np.asarray(refine(sh, obj2, q[1], CFG)), atol=1e-5)
    np.testing.assert_array_equal(out, np.asarray(refine_grasps(sh, objs, idx, q, CFG)))


def test_energy_gradient_matches_finite_differences(setup):
    hand, sh, so = setup
    q33 = _palm_at(hand, sh, so, 0.003)
    t0, R, q0 = qpos33_to_pose(q33)
    contact = jnp.zeros(len(hand.link_names)).at[_palm(hand)].set(1.0)
    # a displaced start so the anchor and the contact term both have slope
    t, q = t0 + jnp.array([0.001, -0.0005, 0.0007]), q0 + 0.02
    f = lambda y: refine_energy(sh, so, y[:3], y[3:], R, contact, t0, q0, CFG)  # noqa: E731
    y = jnp.concatenate([t, q])
    g = np.asarray(jax.grad(f)(y))
    rng = np.random.default_rng(0)
    for _ in range(3):
        v = rng.normal(size=y.shape)
        v[:3] *= 1e-3  # metres against radians: comparable displacements
        v = jnp.asarray(v / np.linalg.norm(v), jnp.float32)
        h = 1e-4
        fd = (float(f(y + h * v)) - float(f(y - h * v))) / (2 * h)
        np.testing.assert_allclose(float(g @ np.asarray(v)), fd, rtol=0.05, atol=0.02)


def test_force_closure_term_is_the_per_contact_net_wrench(setup):
    """With w_fc > 0 the energy grows by w_fc x force_closure_energy / n_c over the contact links' candidates
    (unit forces along the SDF gradient); the palm alone pressing one face is far from balanced."""
    from sdjax.synth import force_closure_energy

    hand, sh, so = setup
    q33 = _palm_at(hand, sh, so, 0.001)
    t0, R, q0 = qpos33_to_pose(q33)
    contact = jnp.zeros(len(hand.link_names)).at[_palm(hand)].set(1.0)
    off = refine_energy(sh, so, t0, q0, R, contact, t0, q0, CFG)
    on = refine_energy(sh, so, t0, q0, R, contact, t0, q0, CFG.replace(w_fc=2.0))
    pos, rot = fk(sh.kin, t0, R, q0)
    sel = np.asarray(sh.contact_link) == _palm(hand)
    cp = (pos[sh.contact_link] + jnp.einsum("kij,kj->ki", rot[sh.contact_link], sh.contact_local))[sel]
    g = jax.vmap(jax.grad(lambda p: sdf_value(so.sdf, p)))(cp)
    n = g / jnp.linalg.norm(g, axis=1, keepdims=True)
    want = 2.0 * float(force_closure_energy(cp, n, so.centre)) / int(sel.sum())
    np.testing.assert_allclose(float(on - off), want, rtol=1e-4)
    assert want > 1.0  # one face pressed: |sum n| is near n_c, so the term is near w_fc


def test_scorer_term_moves_the_grasp_towards_a_higher_logit(setup):
    """With a scorer whose logit falls with the palm's distance (-d_palm), the w_score term pulls the palm closer
    to the face than the same refinement without it (which only pulls the links already within 10 mm)."""
    from sdjax.synth import GraspScorer, feature_names

    hand, sh, so = setup
    names = feature_names(sh)
    w = np.zeros((len(names), 1), np.float32)
    w[names.index("d_palm"), 0] = -1.0
    sc = GraspScorer(mean=jnp.zeros(len(names)), std=jnp.ones(len(names)), weights=(jnp.asarray(w),),
                     biases=(jnp.zeros(1),), feature_names=names)
    q0 = _palm_at(hand, sh, so, 0.02)
    palm = _palm(hand)
    plain = refine_grasp(sh, so, q0, CFG)
    scored = refine_grasp(sh, so, q0, RefineConfig(steps=60, w_score=1.0), sc)
    assert _link_dist(sh, so, scored)[palm] < _link_dist(sh, so, plain)[palm] - 0.002
    objs = stack_objects([so])
    with pytest.raises(ValueError, match="needs a scorer"):
        refine_grasps(sh, objs, jnp.zeros(1, int), q0[None], RefineConfig(steps=5, w_score=1.0))
    batch = refine_grasps(sh, objs, jnp.zeros(1, int), q0[None], RefineConfig(steps=60, w_score=1.0), sc)
    np.testing.assert_allclose(np.asarray(batch[0]), np.asarray(scored), atol=1e-5)
