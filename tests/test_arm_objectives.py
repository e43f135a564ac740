"""A11 goal guidance: the stable form is finite and equals the naive gradient where that is finite."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.tasks.arm import objectives as ob


def _case(scale, seed=0, L=65):
    rng = np.random.default_rng(seed)
    goal = rng.uniform(-0.5, 0.5, 7).astype(np.float32)
    x = goal[None] + scale * rng.normal(size=(L, 7)).astype(np.float32)
    return jnp.asarray(x), {"goal": jnp.asarray(goal)}


@pytest.mark.parametrize("scale", [0.2, 0.05, 0.03])
def test_stable_gradient_matches_naive_where_finite(scale):
    x, c = _case(scale)
    gn = np.asarray(jax.jit(jax.grad(ob.a11_naive))(x, c))
    gs = np.asarray(jax.jit(jax.grad(ob.a11_stable))(x, c))
    assert np.all(np.isfinite(gn)), "case chosen so the naive gradient is finite"
    np.testing.assert_allclose(gs, gn, rtol=2e-5, atol=0)
    # closed form: -exp(1/d)/d^2 sign(x - g)
    d = np.abs(np.asarray(x) - np.asarray(c["goal"])).sum(1)
    ref = -np.exp(1 / d)[:, None] / d[:, None] ** 2 * np.sign(np.asarray(x) - np.asarray(c["goal"]))
    np.testing.assert_allclose(gs, ref, rtol=1e-4)
    np.testing.assert_allclose(float(ob.a11_stable(x, c)), np.log(np.exp(1 / d).sum()), rtol=1e-5)


def test_stable_is_finite_where_naive_overflows():
    x, c = _case(0.0015)  # d ~ 0.008-0.02: exp(1/d) overflows float32
    gn = np.asarray(jax.grad(ob.a11_naive)(x, c))
    assert not np.all(np.isfinite(gn)) or not np.isfinite(float(ob.a11_naive(x, c)))
    gs = np.asarray(jax.grad(ob.a11_stable)(x, c))
    assert np.all(np.isfinite(gs)) and np.isfinite(float(ob.a11_stable(x, c)))
    # After the original's clip(0.2 g, +-0.1), every frame that is not clamped moves by exactly 0.1 towards the goal.
    d = np.abs(np.asarray(x) - np.asarray(c["goal"])).sum(1)
    delta = np.clip(0.2 * gs, -0.1, 0.1)
    free = d > ob.D_MIN
    assert free.any() and (~free).any()
    sgn = np.sign(np.asarray(x) - np.asarray(c["goal"]))
    np.testing.assert_allclose(delta[free], -0.1 * sgn[free])
    np.testing.assert_allclose(delta[~free], 0.0)  # clamped frames get no gradient, as torch.clamp


def test_guide_batch_is_per_sample():
    """The Guide's vmap(grad) on a batch equals the per-sample gradient (no batch coupling)."""
    g = ob.goal_guide("all_frame_exp", scale=0.2)
    xs, cs = zip(*[_case(0.1, seed=s) for s in range(3)])
    X = jnp.stack(xs)
    C = {"goal": jnp.stack([c["goal"] for c in cs])}
    d = np.asarray(g.delta(X, C, jnp.int32(3), jnp.float32(0.0)))
    for i in range(3):
        ref = np.clip(0.2 * np.asarray(jax.grad(ob.a11_stable)(xs[i], cs[i])), -0.1, 0.1)
        np.testing.assert_allclose(d[i], ref, rtol=1e-6)


def test_l1_variants_closed_form():
    x, c = _case(0.3, L=5)
    gl = np.asarray(jax.grad(ob.l1_last_frame)(x, c))
    assert np.all(gl[:-1] == 0)
    np.testing.assert_allclose(gl[-1], -np.sign(np.asarray(x[-1] - c["goal"])) / 7)
    ga = np.asarray(jax.grad(ob.l1_all_frames)(x, c))
    np.testing.assert_allclose(ga, -np.sign(np.asarray(x - c["goal"][None])) / (5 * 7))
    with pytest.raises(ValueError, match="expected one of"):
        ob.goal_guide("nope")


def _one_box_scene(center, half):
    from sdjax.data import tabletop as tt

    K = 8
    kind = np.full(K, tt.EMPTY, np.int32)
    kind[0] = tt.BOX
    pos = np.zeros((K, 3)); pos[0] = center
    size = np.zeros((K, 3)); size[0] = half
    return tt.scene_arrays(tt.TabletopScene(kind=kind, pos=pos, size=size, yaw=np.zeros(K), seed=0))


def test_collision_objective_penetration_value_and_ascent_clears_the_box():
    """A box around the hand's spheres: phi equals minus the summed margin violations (checked against
    sphere_clearance directly), the gradient-ascent step reduces the violation, and a clear scene gives phi = 0."""
    from sdjax.data import tabletop as tt
    from sdjax.robots import franka

    model = franka.load_franka()
    q = jnp.asarray(franka.Q_READY)
    c = franka.sphere_centers(model, q)
    hand = np.asarray(c[np.asarray(model.sphere_link) == 7]).mean(0)
    geoms = {k: jnp.asarray(v) for k, v in _one_box_scene(hand, [0.04, 0.04, 0.04]).items()}
    x = jnp.tile(franka.normalize_joints(q)[None], (20, 1))
    phi = ob.collision_objective(model, margin=0.03, frames=16)
    cl = tt.sphere_clearance(geoms, c, jnp.asarray(model.sphere_radius, jnp.float32))
    ref = -16 * float(jnp.sum(jnp.where(jnp.asarray(model.sphere_link) > 0, jax.nn.relu(0.03 - cl), 0.0)))
    v = float(phi(x, {"geoms": geoms}))
    assert v < -0.1 and v == pytest.approx(ref, rel=1e-5)
    g = jax.grad(phi)(x, {"geoms": geoms})
    assert float(jnp.abs(g[0]).max()) == 0.0 and float(jnp.abs(g[17:]).max()) == 0.0  # frame 0 and late frames
    x2 = x + 0.01 * g / jnp.abs(g).max()
    assert float(phi(x2, {"geoms": geoms})) > v
    far = {k: jnp.asarray(v_) for k, v_ in _one_box_scene([5.0, 5.0, 0.1], [0.05, 0.05, 0.05]).items()}
    far["pos"] = far["pos"].at[0].set(jnp.array([5.0, 5.0, 5.0]))  # the table far away too
    assert float(phi(x, {"geoms": far})) == 0.0


def test_collision_objective_chord_sees_the_segment_to_the_pd_target():
    """Frames 0 and 1..16 clear a box that sits on the straight joint-space segment from frame 0 to frame 10 (the
    hand swept through it by joint 1): phi is 0 without the chord term, negative with it, and its gradient acts on
    the target frame 10 only among the plan frames."""
    from sdjax.robots import franka

    model = franka.load_franka()
    qa = np.asarray(franka.Q_READY, np.float32).copy(); qa[0] -= 0.8
    qb = np.asarray(franka.Q_READY, np.float32).copy(); qb[0] += 0.8
    mid = jnp.asarray((qa + qb) / 2)
    c = franka.sphere_centers(model, mid)
    hand = np.asarray(c[np.asarray(model.sphere_link) == 7]).mean(0)
    geoms = {k: jnp.asarray(v) for k, v in _one_box_scene(hand, [0.04, 0.04, 0.04]).items()}
    x = jnp.tile(franka.normalize_joints(jnp.asarray(qb))[None], (20, 1)).at[0].set(franka.normalize_joints(jnp.asarray(qa)))
    assert float(ob.collision_objective(model, frames=16)(x, {"geoms": geoms})) == 0.0
    phi = ob.collision_objective(model, frames=16, chord=3)  # s = 1/4, 1/2, 3/4: the midpoint is on the chord
    assert float(phi(x, {"geoms": geoms})) < -0.05
    g = np.asarray(jax.grad(phi)(x, {"geoms": geoms}))
    assert np.abs(g[10]).max() > 0 and np.abs(np.delete(g, [0, 10], axis=0)).max() == 0.0
    # The guides see the posterior mean, whose frame 0 is re-inpainted only after the step: the chord starts at
    # cond["start"] when given. Frame 0 moved onto qb: no chord through the box unless "start" says qa.
    xb = x.at[0].set(x[1])
    assert float(phi(xb, {"geoms": geoms})) == 0.0
    v_start = float(phi(xb, {"geoms": geoms, "start": franka.normalize_joints(jnp.asarray(qa))}))
    assert v_start == pytest.approx(float(phi(x, {"geoms": geoms})), rel=1e-5)
    with pytest.raises(ValueError, match="chord"):
        ob.collision_guide(1.0, chord=-1)
    with pytest.raises(ValueError, match="inner"):
        ob.collision_guide(1.0, inner_steps=0)


def test_collision_objective_relax_spares_a_goal_beside_a_box():
    """A box a centimetre or two from the hand at the goal: with a fixed 3 cm margin, plan frames resting at the
    goal are pushed away (phi < 0); with ``relax`` each sphere's margin drops to its clearance at the goal and the
    start, so those frames cost nothing, while frames nearer the box than the goal still do, by exactly the relaxed
    margins' violations."""
    from sdjax.data import tabletop as tt
    from sdjax.robots import franka

    model = franka.load_franka()
    radii = jnp.asarray(model.sphere_radius, jnp.float32)
    mask = jnp.asarray(model.sphere_link) > 0
    q = np.asarray(franka.Q_READY, np.float32)
    c = franka.sphere_centers(model, jnp.asarray(q))
    hand = np.asarray(c[np.asarray(model.sphere_link) == 7]).mean(0)
    for d in np.arange(0.05, 0.3, 0.005):  # slide a box along +y until the nearest sphere is 0.5-2.5 cm from it
        geoms = {k: jnp.asarray(v) for k, v in _one_box_scene(hand + [0, d, 0], [0.04, 0.04, 0.04]).items()}
        geoms["pos"] = geoms["pos"].at[0].set(jnp.array([5.0, 5.0, 5.0]))  # the table out of the way
        cl_goal = tt.sphere_clearance(geoms, c, radii)
        if 0.005 < float(jnp.min(jnp.where(mask, cl_goal, 1.0))) < 0.025:
            break
    else:
        raise AssertionError("no box offset gives a 0.5-2.5 cm goal clearance")
    g = franka.normalize_joints(jnp.asarray(q))
    cond = {"geoms": geoms, "goal": g, "start": g}
    x = jnp.tile(g[None], (20, 1))
    assert float(ob.collision_objective(model, margin=0.03, frames=16)(x, cond)) < 0
    relaxed = ob.collision_objective(model, margin=0.03, frames=16, relax=True)
    assert float(relaxed(x, cond)) == 0.0
    # frames whose joint 1 turns the hand toward the box come closer than the goal did
    qn = q.copy(); qn[0] += 0.15
    cn = franka.sphere_centers(model, jnp.asarray(qn))
    cl_n = tt.sphere_clearance(geoms, cn, radii)
    m = jnp.clip(cl_goal, 0.0, 0.03)
    ref = -16 * float(jnp.sum(jnp.where(mask, jax.nn.relu(m - cl_n), 0.0)))
    xn = jnp.tile(franka.normalize_joints(jnp.asarray(qn))[None], (20, 1)).at[0].set(g)
    v = float(relaxed(xn, cond))
    assert ref < 0 and v == pytest.approx(ref, rel=1e-5)
    assert float(jnp.abs(jax.grad(relaxed)(xn, cond)).max()) > 0
