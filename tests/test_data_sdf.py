"""SDF grids: construction vs closed forms (box, sphere), pure-JAX query under jit/vmap/grad."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from sdjax.data.sdf import (build_sdf_grid, closest_points_on_triangles, convex_union_sdf_grid, sdf_query, sdf_value,
                             stack_sdf_grids)

HALF = np.array([0.03, 0.02, 0.05])
RADIUS = 0.04


def box_sdf(p, h=HALF):
    q = np.abs(p) - h
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


@pytest.fixture(scope="module")
def box_grid():
    box = trimesh.creation.box(extents=2 * HALF)
    return build_sdf_grid(box.vertices, box.faces, n=48)


@pytest.fixture(scope="module")
def sphere_grid():
    s = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS)
    return build_sdf_grid(s.vertices, s.faces, n=48)


def _nodes(g):
    n = g.values.shape[0]
    ax = np.arange(n) * float(g.spacing)
    return np.asarray(g.origin) + np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)


def test_closest_point_on_triangle_matches_dense_sampling():
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 3))
    u, v = np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401))
    m = (u + v) <= 1
    tri_pts = a + u[m, None] * (b - a) + v[m, None] * (c - a)
    p = rng.normal(size=(50, 3)) * 2
    cp = closest_points_on_triangles(p, *(np.broadcast_to(x, p.shape) for x in (a, b, c)))
    brute = np.min(np.linalg.norm(p[:, None] - tri_pts[None], axis=-1), axis=1)
    d = np.linalg.norm(p - cp, axis=1)
    assert np.all(d <= brute + 1e-12)  # never farther than any sampled triangle point
    assert np.allclose(d, brute, atol=5e-3)  # and as close as the sampling resolution allows


def test_box_grid_nodes_match_closed_form(box_grid):
    ref = box_sdf(_nodes(box_grid))
    err = np.abs(box_grid.values.reshape(-1) - ref)
    assert err.max() < 1e-5  # exact point-triangle distances at the nodes
    assert np.all(np.sign(box_grid.values.reshape(-1))[np.abs(ref) > 1e-6] == np.sign(ref[np.abs(ref) > 1e-6]))


def test_sphere_grid_nodes_match_closed_form(sphere_grid):
    ref = np.linalg.norm(_nodes(sphere_grid), axis=1) - RADIUS
    err = np.abs(sphere_grid.values.reshape(-1) - ref)
    assert err.max() < 3e-4  # icosphere faceting (<0.1 mm) and float32
    inside = ref < -1e-3
    assert np.all(sphere_grid.values.reshape(-1)[inside] < 0) and np.all(sphere_grid.values.reshape(-1)[ref > 1e-3] > 0)


@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_query_near_surface_within_1mm(shape, box_grid, sphere_grid):
    rng = np.random.default_rng(0)
    if shape == "box":
        g = box_grid
        p = rng.uniform(-1, 1, (4000, 3)) * (HALF + 0.006)
        ref = box_sdf(p)
    else:
        g = sphere_grid
        dirs = rng.normal(size=(4000, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        p = dirs * (RADIUS + rng.uniform(-0.006, 0.006, (4000, 1)))
        ref = np.linalg.norm(p, axis=1) - RADIUS
    d, grad = jax.jit(jax.vmap(sdf_query, in_axes=(None, 0)))(g, jnp.asarray(p))
    d = np.asarray(d)
    near = np.abs(ref) < 0.006
    assert near.sum() > 1000
    assert np.abs(d - ref)[near].max() < 1e-3
    far_enough = np.abs(ref) > 1e-3
    assert np.all(np.sign(d[far_enough]) == np.sign(ref[far_enough]))
    gn = np.linalg.norm(np.asarray(grad), axis=1)
    assert np.all(np.isfinite(gn))


def test_gradient_points_outward_and_matches_finite_differences(box_grid):
    p = jnp.array([0.031, 0.003, -0.011])  # just outside the +x face
    d, g = sdf_query(box_grid, p)
    assert np.allclose(np.asarray(g), [1.0, 0.0, 0.0], atol=1e-3)
    assert abs(float(d) - 0.001) < 1e-5
    # jax.grad of the value equals the returned gradient and central differences (away from cell boundaries).
    q = jnp.array([0.0123, -0.0071, 0.0311], dtype=jnp.float32)
    g_auto = jax.jit(jax.grad(sdf_value, argnums=1))(box_grid, q)
    g_ret = jax.jit(sdf_query)(box_grid, q)[1]
    eps = 1e-4
    val = jax.jit(jax.vmap(sdf_value, in_axes=(None, 0)))
    steps = eps * np.eye(3, dtype=np.float32)
    fd = (np.asarray(val(box_grid, q + steps)) - np.asarray(val(box_grid, q - steps))) / (2 * eps)
    assert np.allclose(g_auto, g_ret)
    assert np.allclose(np.asarray(g_ret), fd, atol=2e-2)


def test_outside_grid_extrapolates_distance(box_grid):
    far = jnp.array([0.5, 0.0, 0.0])
    d, g = sdf_query(box_grid, far)
    assert abs(float(d) - (0.5 - HALF[0])) < 2e-3
    assert np.allclose(np.asarray(g), [1.0, 0.0, 0.0], atol=1e-2)


def test_stacked_grids_vmap_equals_single(box_grid, sphere_grid):
    st = stack_sdf_grids([box_grid, sphere_grid])
    p = jnp.array([[0.01, 0.02, 0.0], [0.0, 0.0, 0.035]])
    d_st, _ = jax.vmap(sdf_query)(st, p)
    assert np.allclose(d_st, [sdf_query(box_grid, p[0])[0], sdf_query(sphere_grid, p[1])[0]], atol=1e-7)
    with pytest.raises(ValueError, match="same resolution"):
        small = build_sdf_grid(trimesh.creation.box().vertices * 0.05, trimesh.creation.box().faces, n=8)
        stack_sdf_grids([box_grid, small])


def test_bad_input_raises():
    with pytest.raises(ValueError, match="vertices"):
        build_sdf_grid(np.zeros((3, 2)), np.zeros((4, 3), int))


def test_convex_union_grid_is_the_min_of_the_pieces_closed_forms(box_grid):
    """Two overlapping boxes (one shifted, as a decomposition's pieces): every node equals the minimum of the two
    boxes' closed-form SDFs (exact outside; inside, the deeper piece), on the given grid's layout."""
    shift = np.array([0.02, 0.0, 0.01])
    small = np.array([0.02, 0.02, 0.02])
    a = trimesh.creation.box(extents=2 * HALF)
    b = trimesh.creation.box(extents=2 * small)
    b.apply_translation(shift)
    g = convex_union_sdf_grid([(a.vertices, a.faces), (b.vertices, b.faces)], box_grid)
    assert g.values.shape == box_grid.values.shape and np.allclose(g.origin, box_grid.origin)
    x = _nodes(g)
    ref = np.minimum(box_sdf(x), box_sdf(x - shift, small))
    near = ref <= 0.01  # the band: exact there; beyond it the mesh grid's value (here the first box's) or more
    assert np.abs(g.values.reshape(-1)[near] - ref[near]).max() < 1e-5
    assert np.all(g.values.reshape(-1)[~near] >= 0.01)
    # the second box sticks out of the first along +x: there the union is inside where the first box alone is not
    p = np.array([[0.035, 0.0, 0.01]])
    assert box_sdf(p)[0] > 0 and float(sdf_value(jax.tree.map(jnp.asarray, g), jnp.asarray(p[0]))) < 0
    with pytest.raises(ValueError, match="at least one"):
        convex_union_sdf_grid([], box_grid)
