"""Guide: scale modes, clip orders, dim masks, schedules, inner steps and sequencing, against closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.diffusion import Guide, apply_guides

B, L, D = 3, 2, 4
W = jnp.arange(L * D, dtype=jnp.float32).reshape(L, D) / 4.0 - 0.5  # grad of the linear objective


def lin_phi(x, cond):
    return jnp.sum(W * x) * cond["k"]


def quad_phi(x, cond):
    return -jnp.sum((x - cond["c"]) ** 2)


def _cond():
    return {"k": jnp.array([1.0, 2.0, -1.0]), "c": jnp.arange(B * L * D, dtype=jnp.float32).reshape(B, L, D) / 10}


def _mu():
    return jax.random.normal(jax.random.key(0), (B, L, D))


@pytest.mark.parametrize("mode", ["div_var", "normal"])
@pytest.mark.parametrize("order", ["before_scale", "after_scale"])
def test_linear_objective_closed_form(mode, order):
    lam, clip, var = 0.5, 0.1, 0.03
    guide = Guide(lin_phi, scale=lam, mode=mode, clip=clip, clip_order=order)
    cond, mu = _cond(), _mu()
    out = jax.jit(lambda m, c: apply_guides((guide,), m, c, 5, var))(mu, cond)
    grad = np.asarray(cond["k"])[:, None, None] * np.asarray(W)[None]
    if order == "before_scale":
        d = lam * np.clip(grad, -clip, clip)
    else:
        d = np.clip(lam * grad, -clip, clip)
    if mode == "normal":
        d = d * var
    np.testing.assert_allclose(np.asarray(out - mu), d, rtol=1e-5, atol=1e-7)


def test_clip_orders_differ_as_specified():
    # |g| = 1, lambda = 0.5: before_scale gives 0.5 * 0.1 = 0.05; after_scale gives clip(0.5) = 0.1
    phi = lambda x, c: jnp.sum(x)  # noqa: E731
    mu = jnp.zeros((1, 1, 2))
    before = apply_guides((Guide(phi, scale=0.5, clip_order="before_scale"),), mu, None, 0, 1.0)
    after = apply_guides((Guide(phi, scale=0.5, clip_order="after_scale"),), mu, None, 0, 1.0)
    np.testing.assert_allclose(np.asarray(before), 0.05, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(after), 0.1, rtol=1e-6)
    # small gradients are not clipped, and both orders agree
    phi_s = lambda x, c: 0.01 * jnp.sum(x)  # noqa: E731
    b2 = apply_guides((Guide(phi_s, scale=0.5, clip_order="before_scale"),), mu, None, 0, 1.0)
    a2 = apply_guides((Guide(phi_s, scale=0.5, clip_order="after_scale"),), mu, None, 0, 1.0)
    np.testing.assert_allclose(np.asarray(b2), 0.005, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(a2), 0.005, rtol=1e-5)
    none = apply_guides((Guide(phi, scale=3.0, clip=None),), mu, None, 0, 1.0)
    np.testing.assert_allclose(np.asarray(none), 3.0, rtol=1e-6)


def test_dim_mask_freezes_dims_and_broadcasts():
    mask = np.ones(D)
    mask[:2] = 0.0  # e.g. translation frozen
    guide = Guide(quad_phi, scale=1.0, clip=None, dim_mask=mask)
    cond, mu = _cond(), _mu()
    out = apply_guides((guide,), mu, cond, 3, 1.0)
    np.testing.assert_array_equal(np.asarray(out[..., :2]), np.asarray(mu[..., :2]))
    np.testing.assert_allclose(np.asarray(out[..., 2:]), np.asarray(mu + 2 * (cond["c"] - mu))[..., 2:], rtol=1e-5)
    assert hash(guide) == hash(guide) and isinstance(guide.dim_mask, tuple)
    with pytest.raises(ValueError, match="dim_mask"):
        Guide(quad_phi, dim_mask=np.ones((1, 1, D)))


def test_precondition_clips_and_scales_in_physical_units():
    # z = normalised coords of x = z / p (p = 1 / half-range). phi(x) = sum(c * x) has g_x = c; the preconditioned
    # step must be lam * clip(c) in x, i.e. lam * clip(c) * p in z, not lam * clip(c / p) (clipped per z unit).
    p = np.array([1 / 4.45, 1 / 0.41, 1.0])
    c = np.array([0.05, 0.5, -0.02])
    phi = lambda z, _c: jnp.sum(jnp.asarray(c) * z[0] / jnp.asarray(p))  # noqa: E731
    mu = jnp.zeros((1, 1, 3))
    out = apply_guides((Guide(phi, scale=2.5, precondition=p),), mu, None, 0, 1.0)
    np.testing.assert_allclose(np.asarray(out[0, 0]), 2.5 * np.clip(c, -0.1, 0.1) * p, rtol=1e-5)
    plain = apply_guides((Guide(phi, scale=2.5),), mu, None, 0, 1.0)
    np.testing.assert_allclose(np.asarray(plain[0, 0]), 2.5 * np.clip(c / p, -0.1, 0.1), rtol=1e-5)
    with pytest.raises(ValueError, match="precondition"):
        Guide(phi, precondition=np.array([1.0, 0.0, 1.0]))


def test_box_projects_the_guided_mean():
    phi = lambda x, _c: jnp.sum(x)  # noqa: E731  (pushes every dim up by scale * 0.1 = 0.5)
    mu = jnp.full((1, 1, 3), 0.8)
    box = (np.array([-1.0, -1.0, -np.inf]), np.array([1.0, 1.0, np.inf]))
    out = apply_guides((Guide(phi, scale=5.0, box=box),), mu, None, 0, 1.0)
    np.testing.assert_allclose(np.asarray(out[0, 0]), [1.0, 1.0, 1.3], rtol=1e-6)
    g = Guide(phi, scale=5.0, box=box)
    assert hash(g) == hash(g)
    with pytest.raises(ValueError, match="box"):
        Guide(phi, box=(np.ones(3), np.zeros(3)))


def test_guides_apply_in_sequence_at_updated_mean():
    # guide 1 moves by lam1 * W; guide 2 (phi = |x|^2 / 2, grad x) is evaluated at the moved mean
    g1 = Guide(lambda x, c: jnp.sum(W * x), scale=0.3, clip=None)
    g2 = Guide(lambda x, c: 0.5 * jnp.sum(x * x), scale=0.2, clip=None)
    mu = _mu()
    out = apply_guides((g1, g2), mu, None, 0, 1.0)
    m1 = np.asarray(mu) + 0.3 * np.asarray(W)
    np.testing.assert_allclose(np.asarray(out), m1 + 0.2 * m1, rtol=1e-5)


def test_inner_steps_iterate_at_own_updated_mean():
    # quad phi: each step mu <- mu + lam * 2 (c - mu), so (mu - c) shrinks by (1 - 2 lam) per step
    cond, mu = _cond(), _mu()
    g = Guide(quad_phi, scale=0.1, clip=None, inner_steps=3)
    out = jax.jit(lambda m: apply_guides((g,), m, cond, 0, 1.0))(mu)
    ref = np.asarray(cond["c"]) + (1 - 0.2) ** 3 * np.asarray(mu - cond["c"])
    np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-5, atol=1e-6)


def test_callable_scale_and_schedule_of_t():
    phi = lambda x, c: jnp.sum(x)  # noqa: E731
    g = Guide(phi, scale=lambda t: 0.01 * t, schedule=lambda t: jnp.where(t < 10, 0.0, 2.0), clip=None)
    mu = jnp.zeros((2, 1, 1))
    f = jax.jit(lambda t: apply_guides((g,), mu, None, t, 1.0))
    np.testing.assert_allclose(np.asarray(f(5)), 0.0)
    np.testing.assert_allclose(np.asarray(f(20)), 0.4, rtol=1e-6)


def test_t_max_skips_the_guide_at_higher_timesteps():
    # identity above t_max (the objective is not even evaluated: a NaN objective leaves mu untouched), the same
    # step as an unrestricted guide at and below it
    cond, mu = _cond(), _mu()
    g = Guide(quad_phi, scale=0.1, clip=None, t_max=5)
    free = Guide(quad_phi, scale=0.1, clip=None)
    f = jax.jit(lambda t: apply_guides((g,), mu, cond, t, 1.0))
    np.testing.assert_array_equal(np.asarray(f(6)), np.asarray(mu))
    for t in (0, 5):
        np.testing.assert_allclose(np.asarray(f(t)), np.asarray(apply_guides((free,), mu, cond, t, 1.0)), rtol=1e-6)
    nan = Guide(lambda x, c: jnp.sum(x) * jnp.nan, scale=1.0, clip=None, t_max=0)
    np.testing.assert_array_equal(np.asarray(apply_guides((nan,), mu, cond, 3, 1.0)), np.asarray(mu))


def test_per_sample_gradient_does_not_couple_batch():
    # a batch-mean objective would change sample 0 when sample 2 changes; the per-sample vmap does not
    g = Guide(lambda x, c: -jnp.sum(jnp.abs(x - c["c"]) ** 3), scale=0.7, clip=None)
    cond, mu = _cond(), _mu()
    out = apply_guides((g,), mu, cond, 0, 1.0)
    mu2 = mu.at[2].add(5.0)
    cond2 = {"k": cond["k"], "c": cond["c"].at[2].set(-3.0)}
    out2 = apply_guides((g,), mu2, cond2, 0, 1.0)
    np.testing.assert_array_equal(np.asarray(out[:2]), np.asarray(out2[:2]))
    assert not np.allclose(np.asarray(out[2]), np.asarray(out2[2]))
    single = apply_guides((g,), mu[1:2], jax.tree.map(lambda a: a[1:2], cond), 0, 1.0)
    np.testing.assert_allclose(np.asarray(single[0]), np.asarray(out[1]), rtol=1e-6)


@pytest.mark.parametrize("kwargs, msg", [
    (dict(mode="var"), "mode"), (dict(clip_order="middle"), "clip_order"), (dict(clip=-1.0), "clip"),
    (dict(inner_steps=0), "inner_steps"), (dict(schedule=3.0), "schedule"), (dict(t_max=-1), "t_max"),
    (dict(t_max=2.5), "t_max"),
])
def test_guide_rejects_bad_options(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        Guide(quad_phi, **kwargs)
    with pytest.raises(ValueError, match="fn"):
        Guide(None)


def test_learned_scale_is_differentiable_through_the_sampler():
    # appendix F: lambda(t) from trainable parameters; build the Guide inside the differentiated function
    from sdjax.diffusion import make_schedule, sample_ddpm

    sched = make_schedule(num_steps=10)
    c = jnp.full((4, 1, 2), 0.5)

    def final_objective(theta):
        g = Guide(lambda x, cond: -jnp.sum((x - cond) ** 2), scale=lambda t: theta[0] + theta[1] * t, clip=None)
        x = sample_ddpm(lambda p, x, t, cond: p * x, 0.1, sched, c, jax.random.key(0), (4, 1, 2), guides=(g,))
        return jnp.mean((x - c) ** 2)

    theta = jnp.array([0.05, 0.01])
    val, grad = jax.jit(jax.value_and_grad(final_objective))(theta)
    assert np.all(np.isfinite(np.asarray(grad))) and float(grad[0]) < 0  # more guidance -> closer to c
    h = 1e-3
    fd = (final_objective(theta.at[0].add(h)) - final_objective(theta.at[0].add(-h))) / (2 * h)
    np.testing.assert_allclose(float(grad[0]), float(fd), rtol=2e-2)
