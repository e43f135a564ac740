"""Grasp synthesizer: energy terms on hand-made configurations, gradients vs finite differences, a short run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.data.primitives import make_primitive
from sdjax.data.sim_object import build_sim_object
from sdjax.robots import load_hand, pose_to_qpos33
from sdjax.synth import (
    SynthConfig,
    build_synth_hand,
    energy_terms,
    force_closure_energy,
    grasp_energy,
    init_grasp,
    synth_object,
    synthesize,
)


def test_force_closure_pinch_lower_than_open_hand():
    c = jnp.zeros(3)
    # Pinch: two antipodal contacts on the +-x faces of a 6 cm cube (outward normals), through the centre.
    pinch_p = jnp.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    pinch_n = jnp.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    # Four-finger pinch: two per side, symmetric.
    quad_p = jnp.array([[0.03, 0.01, 0.0], [0.03, -0.01, 0.0], [-0.03, 0.01, 0.0], [-0.03, -0.01, 0.0]])
    quad_n = jnp.array([[1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [-1.0, 0, 0]])
    # Open hand resting on one face: all normals equal.
    open_p = jnp.array([[0.01, 0.03, 0.0], [-0.01, 0.03, 0.0], [0.0, 0.03, 0.01], [0.0, 0.03, -0.01]])
    open_n = jnp.tile(jnp.array([[0.0, 1.0, 0.0]]), (4, 1))
    e_pinch = float(force_closure_energy(pinch_p, pinch_n, c))
    e_quad = float(force_closure_energy(quad_p, quad_n, c))
    e_open = float(force_closure_energy(open_p, open_n, c))
    assert e_pinch < 1e-5 and e_quad < 1e-5
    np.testing.assert_allclose(e_open, 4.0, atol=1e-5)  # |sum n| = 4, torques cancel by symmetry
    # An off-centre pinch (contacts offset along y on opposite faces) leaves a torque: 2 * 0.01 about z.
    off_p = jnp.array([[0.03, 0.01, 0.0], [-0.03, -0.01, 0.0]])
    np.testing.assert_allclose(float(force_closure_energy(off_p, pinch_n, c)), 0.02, atol=1e-6)


@pytest.fixture(scope="module")
def setup():
    obj = build_sim_object(make_primitive("cube_medium"), "cube_medium")
    hand = load_hand("shadowhand", points_per_link=16)
    return build_synth_hand(hand), synth_object(obj, n_points=128)


def test_energy_terms_hand_made(setup):
    sh, so = setup
    terms = jax.jit(energy_terms)
    c = jnp.arange(4)
    q = jnp.asarray(0.2 * (np.asarray(sh.kin.upper) - np.asarray(sh.kin.lower)) + np.asarray(sh.kin.lower))
    R = jnp.eye(3)
    # Palm centre 0.5 m from the cube: no penetration of any kind, a large contact distance.
    far = terms(sh, so, pose_to_qpos33(jnp.array([0.5, 0, 0]) - sh.palm_centre, R, q), c)
    assert float(far["pen_hand"]) == 0 and float(far["pen_obj"]) == 0 and float(far["joint"]) == 0
    assert float(far["dis"]) > 4 * 0.4
    # Palm centre at the cube centre: deep penetration both ways, contacts near the surface.
    deep = terms(sh, so, pose_to_qpos33(-sh.palm_centre, R, q), c)
    assert float(deep["pen_hand"]) > 0.1 and float(deep["pen_obj"]) > 0.1
    assert float(deep["dis"]) < float(far["dis"])
    # The sphere proxies against the SDF: none when far; at the centre, the closed form of the cube's SDF.
    assert float(far["pen_sphere"]) == 0
    from sdjax.robots import fk, qpos33_to_pose

    t, Rm, q24 = qpos33_to_pose(pose_to_qpos33(-sh.palm_centre, R, q))
    pos, rot = fk(sh.kin, t, Rm, q24)
    sw = np.asarray(pos[sh.sphere_link] + jnp.einsum("sij,sj->si", rot[sh.sphere_link], sh.sphere_local))
    half = 0.5 * (np.asarray(so.points).max(0) - np.asarray(so.points).min(0))
    qd = np.abs(sw - 0.5 * (np.asarray(so.points).max(0) + np.asarray(so.points).min(0))) - half
    box = np.linalg.norm(np.maximum(qd, 0), axis=-1) + np.minimum(qd.max(-1), 0)
    ref = np.maximum(np.asarray(sh.sphere_radius) - box, 0)
    assert ref.sum() > 0.05
    np.testing.assert_allclose(float(deep["pen_sphere"]), ref.sum(), atol=2e-3 * (ref > 0).sum())
    # w_pen_sphere (static, 0 by default) adds exactly its weight times the term to the total energy
    from sdjax.synth import EnergyWeights

    x = pose_to_qpos33(-sh.palm_centre, R, q)
    e0 = float(jax.jit(grasp_energy)(sh, so, x, c))
    e1 = float(jax.jit(grasp_energy)(sh, so, x, c, EnergyWeights(w_pen_sphere=100.0)))
    np.testing.assert_allclose(e1 - e0, 100.0 * float(deep["pen_sphere"]), rtol=1e-4)
    # Joint limits: only the violation counts, in rad.
    qv = q.at[3].set(sh.kin.upper[3] + 0.3)
    viol = terms(sh, so, pose_to_qpos33(jnp.array([0.5, 0, 0]), R, qv), c)
    np.testing.assert_allclose(float(viol["joint"]), 0.3, atol=1e-5)
    # Self-penetration: folding the little finger across the ring finger (LFJ4 at +1 rad past its range).
    qs = q.at[15].set(-1.2).at[10].set(0.43)
    assert float(terms(sh, so, pose_to_qpos33(jnp.array([0.5, 0, 0]), R, qs), c)["spen"]) > float(far["spen"])


def test_energy_gradient_matches_finite_differences(setup):
    sh, so = setup
    c = jnp.array([0, 20, 40, 60])
    f = jax.jit(lambda x: grasp_energy(sh, so, x, c))
    df = jax.jit(jax.grad(lambda x: grasp_energy(sh, so, x, c)))
    # Smooth regime: hand 10 cm from the cube (no penetration, only force closure + contact distance terms).
    # Near contact the SDF is trilinear (piecewise) and the penetration terms are hinges, so finite
    # differences are only checked away from those kinks.
    q = 0.3 * (sh.kin.upper - sh.kin.lower) + sh.kin.lower
    x = pose_to_qpos33(jnp.array([0.0, 0.10, 0.0]) - sh.palm_centre, jnp.eye(3), q)
    g = np.asarray(df(x))
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 1e-2
    eps = 1e-3
    for i in [0, 1, 2, 4, 7, 12, 20]:
        e = jnp.zeros(33).at[i].set(eps)
        fd = (float(f(x + e)) - float(f(x - e))) / (2 * eps)
        np.testing.assert_allclose(g[i], fd, rtol=0.05, atol=0.02 * np.abs(g).max())
    # Near the object (all terms active): the gradient is a descent direction.
    x0 = init_grasp(sh, so, jax.random.key(4), SynthConfig(dist_max=0.0))
    g0 = df(x0)
    assert np.all(np.isfinite(np.asarray(g0)))
    assert float(f(x0 - 1e-4 * g0 / jnp.linalg.norm(g0))) < float(f(x0))


def test_short_synthesis_lowers_energy_and_is_deterministic(setup):
    sh, so = setup
    cfg = SynthConfig(num_steps=60)
    r = synthesize(sh, so, jax.random.key(0), 4, cfg)
    e0, e1 = np.asarray(r.energy_init), np.asarray(r.energy)
    assert np.all(np.isfinite(e1))
    assert np.median(e1) < 0.7 * np.median(e0)
    r2 = synthesize(sh, so, jax.random.key(0), 4, cfg)
    np.testing.assert_array_equal(np.asarray(r2.qpos), np.asarray(r.qpos))
    # Output rotations are orthonormal 6-D columns.
    a, b = np.asarray(r.qpos[:, 3:6]), np.asarray(r.qpos[:, 6:9])
    np.testing.assert_allclose(np.linalg.norm(a, axis=-1), 1, atol=1e-5)
    np.testing.assert_allclose(np.sum(a * b, -1), 0, atol=1e-5)


def test_synthesize_rows_matches_per_object_synthesis(setup):
    """Rows of several objects under one jit give the grasps ``synthesize`` gives each object from the same keys."""
    from sdjax.synth import stack_objects, synthesize_rows

    sh, so = setup
    other = synth_object(build_sim_object(make_primitive("cylinder_small"), "cylinder_small"), n_points=128)
    cfg = SynthConfig(num_steps=10)
    k0, k1 = jax.random.key(3), jax.random.key(5)
    ref = [synthesize(sh, so, k0, 2, cfg), synthesize(sh, other, k1, 2, cfg)]
    keys = jnp.stack([jax.random.fold_in(k0, 0), jax.random.fold_in(k1, 0), jax.random.fold_in(k0, 1),
                      jax.random.fold_in(k1, 1)])
    r = synthesize_rows(sh, stack_objects([so, other]), jnp.array([0, 1, 0, 1]), keys, cfg)
    for row, (o, b) in enumerate([(0, 0), (1, 0), (0, 1), (1, 1)]):
        np.testing.assert_allclose(np.asarray(r.qpos[row]), np.asarray(ref[o].qpos[b]), atol=2e-5)
        np.testing.assert_allclose(float(r.energy[row]), float(ref[o].energy[b]), rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="equal point counts"):
        stack_objects([so, synth_object(build_sim_object(make_primitive("cylinder_small"), "c"), n_points=64)])


def test_force_closure_weighted_thumb_balances_a_one_against_four_pinch():
    """A thumb on +x against four finger contacts on -x: unit forces leave |sum n| = 3; a thumb force of K - 1 = 4
    balances it (and the symmetric finger contacts leave no torque)."""
    c = jnp.zeros(3)
    p = jnp.array([[0.03, 0.0, 0.0], [-0.03, 0.01, 0.01], [-0.03, -0.01, 0.01], [-0.03, 0.01, -0.01],
                   [-0.03, -0.01, -0.01]])
    n = jnp.array([[1.0, 0, 0]] + [[-1.0, 0, 0]] * 4)
    np.testing.assert_allclose(float(force_closure_energy(p, n, c)), 3.0, atol=1e-5)
    np.testing.assert_allclose(float(force_closure_energy(p, n, c, jnp.array([4.0, 1, 1, 1, 1]))), 0.0, atol=1e-5)
    np.testing.assert_allclose(float(force_closure_energy(p, n, c, jnp.ones(5))), 3.0, atol=1e-6)


def _box_object(size):
    import trimesh

    return synth_object(build_sim_object(trimesh.creation.box(extents=size), f"box_{size}"), n_points=512)


def test_init_support_distance_and_aligned_roll(setup):
    """``init_distance="support"`` puts the palm centre its distance beyond the supporting plane of the object's
    points (the bounding radius is larger for a long box); ``init_roll="aligned"`` points the fingers along the box's
    thinnest extent across the approach."""
    from sdjax.robots import qpos33_to_pose

    sh, _ = setup
    box = _box_object((0.20, 0.06, 0.03))  # long along x, thinnest along z
    keys = jax.random.split(jax.random.key(11), 64)
    for mode in ("radius", "support"):
        cfg = SynthConfig(init_distance=mode, init_roll="aligned", roll_jitter=0.0, tilt_jitter=0.0, dist_min=0.01,
                          dist_max=0.01)
        q = jax.vmap(lambda k: init_grasp(sh, box, k, cfg))(keys)
        t, R, _ = jax.vmap(qpos33_to_pose)(q)
        palm = np.asarray(t + jnp.einsum("bij,j->bi", R, sh.palm_centre)) - np.asarray(box.centre)
        approach = np.asarray(jnp.einsum("bij,j->bi", R, sh.palm_normal))  # palm normal in the object frame
        u = -approach
        along = np.sum(palm * u, -1)
        np.testing.assert_allclose(np.linalg.norm(palm - along[:, None] * u, axis=-1), 0, atol=1e-5)
        pts = np.asarray(box.points - box.centre)
        h = np.max(pts @ u.T, axis=0)
        want = (h if mode == "support" else float(box.radius)) + 0.01
        np.testing.assert_allclose(along, want, atol=1e-5)
        # Fingers curl along the minor axis of the points across the approach: least spread along them.
        fingers = np.asarray(jnp.einsum("bij,j->bi", R, sh.finger_axis))
        np.testing.assert_allclose(np.sum(fingers * approach, -1), 0, atol=1e-5)
        across = np.cross(approach, fingers)
        pts = pts - pts.mean(0)
        assert np.all(np.var(pts @ fingers.T, axis=0) <= np.var(pts @ across.T, axis=0) + 1e-7)
    # Approaches along the box axes: the fingers go along the thinner of the two other axes.
    from sdjax.synth._optimize import _aligned_rotation

    for approach, thin in (((0, 0, -1.0), 1), ((-1.0, 0, 0), 2), ((0, -1.0, 0), 2)):
        R = _aligned_rotation(sh, jnp.asarray(approach), box)
        np.testing.assert_allclose(np.asarray(R @ sh.palm_normal), approach, atol=1e-5)
        np.testing.assert_allclose(np.abs(np.asarray(R @ sh.finger_axis))[thin], 1.0, atol=1e-3)
        np.testing.assert_allclose(np.linalg.det(np.asarray(R)), 1.0, atol=1e-5)
    with pytest.raises(ValueError, match="init_roll"):
        init_grasp(sh, box, keys[0], SynthConfig(init_roll="spiral"))
