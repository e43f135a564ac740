"""Human-pose guidance objectives (A6-A8) and metrics on closed forms and hand-made scenes with the built-in body."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.bodies import builtin_vertices, load_builtin_body, standing_pose
from sdjax.data.scene_sdf import SceneSDF, boxes_sdf_grid, scene_sdf_query
from sdjax.tasks.human import (
    apd,
    clean_contact_score,
    collision_loss,
    collision_loss_batch,
    contact_loss,
    contact_score,
    diversity,
    non_collision_score,
    non_collision_sdf_score,
    penetration_depth,
    pose_objective,
    smoothness_loss,
    std_over_samples,
)


@dataclasses.dataclass(frozen=True)
class _Box:
    center: tuple
    size: tuple
    yaw: float = 0.0


def _floor_sdf(n=8, align=False):
    """SDF = z over [-1, 1]^3 (exact under trilinear interpolation)."""
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    if align:
        z = np.linspace(-1, 1, n)
    else:
        z = -1 + (np.arange(n) + 0.5) * 2.0 / n
    vals = np.broadcast_to(z[None, None, :], (n, n, n)).astype(np.float32)
    return SceneSDF(lo=jnp.asarray(lo, jnp.float32), hi=jnp.asarray(hi, jnp.float32), values=jnp.asarray(vals),
                    align_corners=align)


@pytest.mark.parametrize("align", [False, True])
def test_sdf_query_linear_field_and_border(align):
    sdf = _floor_sdf(align=align)
    p = jnp.array([[0.3, -0.2, 0.17], [0.0, 0.9, -0.55], [0.5, 0.5, 5.0]])
    d = jax.jit(scene_sdf_query)(sdf, p)
    top = 1.0 if align else 1 - 1.0 / 8  # border padding: the last voxel's value
    np.testing.assert_allclose(d, [0.17, -0.55, top], atol=1e-6)


def test_boxes_sdf_grid_exact_at_nodes():
    box = _Box((0.0, 0.0, 0.5), (1.0, 0.6, 0.4), 0.3)
    sdf = boxes_sdf_grid([box], floor_z=0.0, lo=[-1, -1, -0.2], hi=[1, 1, 1.2], dim=41)
    p = jnp.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0], [0.0, 0.0, -0.1], [0.9, 0.9, 0.9]])
    d = np.asarray(scene_sdf_query(sdf, p))
    np.testing.assert_allclose(d[:3], [-0.2, 0.3, -0.1], atol=1e-3)
    assert 0.4 < d[3] < 0.9


def test_collision_loss_closed_form_and_gradient():
    sdf = _floor_sdf(16, align=True)
    v = jnp.array([[0.1, 0.2, -0.3], [0.0, 0.0, -0.1], [0.3, 0.3, 0.4]])
    np.testing.assert_allclose(collision_loss(v, sdf), 0.2, atol=1e-5)
    g = jax.grad(collision_loss)(v, sdf)
    np.testing.assert_allclose(g[:, 2], [-0.5, -0.5, 0.0], atol=1e-4)  # raising a penetrating vertex lowers it
    assert float(collision_loss(v.at[:, 2].set(0.5), sdf)) == 0.0


def test_collision_per_sample_vs_pooled():
    sdf = _floor_sdf(16, align=True)
    a = jnp.array([[[0.0, 0.0, -0.4], [0.0, 0.0, 0.2]], [[0.0, 0.0, -0.1], [0.0, 0.0, -0.1]]])
    per = collision_loss_batch(a, sdf)
    np.testing.assert_allclose(per, [0.4, 0.1], atol=1e-5)
    pooled = collision_loss_batch(a, sdf, pool_over_batch=True)
    np.testing.assert_allclose(pooled, [0.2, 0.2], atol=1e-5)
    # per-sample gradients do not depend on the other samples; pooled ones do
    g = lambda x, pool: jax.grad(lambda y: collision_loss_batch(y, sdf, pool_over_batch=pool)[0])(x)  # noqa: E731
    b = a.at[1].set(a[1] - 0.2)
    np.testing.assert_allclose(g(a, False)[0], g(b, False)[0], atol=1e-6)
    assert np.abs(g(b, False)[1]).max() == 0.0
    assert np.abs(g(a, True)[1]).max() > 0


def test_contact_loss_true_vs_squared_and_mask():
    xs, ys = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    floor = jnp.asarray(np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], -1), jnp.float32)
    v = jnp.array([[0.0, 0.0, 0.1], [0.5, 0.5, 0.1], [0.2, 0.2, 0.3]])
    down = jnp.array([[0.0, 0.0, -1.0], [0.1, 0.0, -1.0], [0.0, 0.0, 1.0]])  # third faces up: masked out
    np.testing.assert_allclose(contact_loss(v, down, floor), 0.1, atol=1e-5)
    np.testing.assert_allclose(contact_loss(v, down, floor, squared_distance=True), 0.01, atol=1e-6)
    tilted = down.at[1].set(jnp.array([0.5, 0.0, -0.5]))  # 45 deg from down: outside the 15 deg cone
    np.testing.assert_allclose(contact_loss(v, tilted, floor), 0.1, atol=1e-5)
    g = jax.grad(contact_loss)(v, down, floor)
    np.testing.assert_allclose(g[:, 2], [0.5, 0.5, 0.0], atol=1e-3)
    gn = jax.grad(contact_loss, argnums=1)(v, down, floor)
    assert float(jnp.abs(gn).max()) == 0.0  # normals are detached
    # dead zone: distances 0.1 and 0.1 less a 0.04 margin; a vertex inside the margin adds 0 and pulls no further
    np.testing.assert_allclose(contact_loss(v, down, floor, margin=0.04), 0.06, atol=1e-5)
    near = v.at[0, 2].set(0.03)
    np.testing.assert_allclose(contact_loss(near, down, floor, margin=0.04), 0.03, atol=1e-5)
    gm = jax.grad(lambda x: contact_loss(x, down, floor, margin=0.04))(near)
    np.testing.assert_allclose(gm[:, 2], [0.0, 0.5, 0.0], atol=1e-3)


def test_smoothness_closed_form_and_gradient():
    t = jnp.arange(6.0)[:, None, None]
    acc = jnp.array([0.2, -0.1, 0.05])
    traj = 0.5 * acc * t**2 + jnp.zeros((6, 4, 3))
    np.testing.assert_allclose(smoothness_loss(traj), jnp.mean(acc**2), rtol=1e-5)
    x = jnp.asarray(np.random.default_rng(0).normal(size=(5, 3, 3)), jnp.float32)
    g = jax.grad(smoothness_loss)(x)
    e = jnp.zeros_like(x).at[2, 1, 0].set(1e-2)
    fd = (smoothness_loss(x + e) - smoothness_loss(x - e)) / 2e-2
    np.testing.assert_allclose(g[2, 1, 0], fd, rtol=1e-3)
    with pytest.raises(ValueError, match="T >= 3"):
        smoothness_loss(x[:2])


def test_apd_std_closed_form():
    a = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    assert apd(a) == pytest.approx(5.0)
    assert apd(np.array([[0.0], [1.0], [3.0]])) == pytest.approx((1 + 3 + 2) * 2 / 6)
    assert std_over_samples(a) == pytest.approx((1.5 + 2.0 + 0.0) / 3)
    d = diversity(a, a[:, :2], a.reshape(2, 1, 3))
    assert d["apd_transl"] == d["apd_markers"] == pytest.approx(5.0)


# ------------------------------------------------------------------------------- hand-made scenes, built-in body

@pytest.fixture(scope="module")
def body():
    return load_builtin_body()


def _box_points(box, step=0.01):
    """Surface samples of an axis-aligned box, (N, 3)."""
    c, s = np.asarray(box.center), np.asarray(box.size)
    pts = []
    for ax in range(3):
        o = [i for i in range(3) if i != ax]
        u, w = np.meshgrid(np.arange(-s[o[0]] / 2, s[o[0]] / 2 + 1e-9, step),
                           np.arange(-s[o[1]] / 2, s[o[1]] / 2 + 1e-9, step))
        for sign in (-1, 1):
            p = np.zeros((u.size, 3))
            p[:, o[0]], p[:, o[1]], p[:, ax] = u.ravel(), w.ravel(), sign * s[ax] / 2
            pts.append(p + c)
    return np.concatenate(pts).astype(np.float32)


def _sitting_pose(body):
    x = standing_pose().copy()
    for n in ("hip_y_right", "hip_y_left", "knee_right", "knee_left"):
        x[6 + body.joint_names.index(n)] = -np.pi / 2
    return x


def _contact_idx(body):
    return jnp.asarray(np.nonzero(np.asarray(body.contact_mask))[0])


def test_body_inside_box_collides(body):
    v, n = builtin_vertices(body, jnp.asarray(standing_pose(), jnp.float32))
    box = _Box((0.0, 0.0, 0.75), (0.8, 0.8, 1.7))  # the whole body is inside
    sdf = boxes_sdf_grid([box], floor_z=-1.0, lo=[-1.5, -1.5, -0.5], hi=[1.5, 1.5, 2.0], dim=48)
    assert float(collision_loss(v, sdf)) > 0.1
    assert float(non_collision_sdf_score(v, sdf)) == 0.0
    # a table top passing through the torso: its surface points fall inside the body
    top = _Box((0.0, 0.0, 1.1), (0.8, 0.8, 0.04))
    pts = jnp.asarray(_box_points(top))
    s = float(non_collision_score(pts, v, n))
    assert 0.5 < s < 0.999
    far = float(non_collision_score(pts + jnp.array([3.0, 0.0, 0.0]), v, n))
    assert far == 1.0


def test_body_on_seat_has_contact(body):
    x = _sitting_pose(body)
    v, n = builtin_vertices(body, jnp.asarray(x, jnp.float32))
    pm = np.asarray(body.part_mask)
    vg = np.asarray(v)[pm[1] | pm[6]]  # gluteus and thighs rest on the seat
    seat_top = 0.45
    x[2] += seat_top + 0.005 - vg[:, 2].min()
    x[0] -= np.asarray(v)[pm[1], 0].mean()
    v, n = builtin_vertices(body, jnp.asarray(x, jnp.float32))
    floor_z = float(v[:, 2].min()) - 0.005  # feet just above the floor
    seat = _Box((0.0, 0.0, (seat_top + floor_z) / 2), (0.5, 0.5, seat_top - floor_z))
    floor = _Box((0.0, 0.0, floor_z - 0.05), (3.0, 3.0, 0.1))
    pts = jnp.asarray(np.concatenate([_box_points(seat), _box_points(floor, 0.02)]))
    ci = _contact_idx(body)
    assert float(contact_score(v[ci], pts)) == 1.0
    up = v + jnp.array([0.0, 0.0, 0.1])
    assert float(contact_score(up[ci], pts)) == 0.0  # 10 cm above: no contact by true distance
    assert float(contact_score(up[ci], pts, squared_distance=True)) == 1.0  # the original's squared threshold
    sdf = boxes_sdf_grid([seat], floor_z=floor_z, lo=[-1.5, -1.5, -0.2], hi=[1.5, 1.5, 1.8], dim=48)
    assert float(collision_loss(v, sdf)) == 0.0
    # resting on the seat is clean contact; sunk 10 cm into it, the paper's score still says contact, the clean one not
    assert float(penetration_depth(v, sdf)) < 0.005
    assert float(clean_contact_score(v[ci], v, pts, sdf)) == 1.0
    sunk = v - jnp.array([0.0, 0.0, 0.1])
    assert float(contact_score(sunk[ci], pts)) == 1.0
    np.testing.assert_allclose(float(penetration_depth(sunk, sdf)), 0.1 - 0.005, atol=0.01)
    assert float(clean_contact_score(sunk[ci], sunk, pts, sdf)) == 0.0
    assert float(clean_contact_score(up[ci], up, pts, sdf)) == 0.0  # clean but not touching
    obj = jax.jit(pose_objective)
    low, high = float(obj(v, n, ci, sdf, pts)), float(obj(up, n, ci, sdf, pts))
    assert low < high  # sitting on the seat is better than hovering above it

    # guidance gradient w.r.t. the pose matches finite differences (collision + contact through FK)
    def phi(xx):
        vv, nn = builtin_vertices(body, xx)
        return pose_objective(vv, nn, ci, sdf, pts)

    xj = jnp.asarray(x, jnp.float32).at[2].add(0.05)
    g = jax.jit(jax.grad(phi))(xj)
    f = jax.jit(phi)
    for k in (0, 2, 5):
        e = jnp.zeros(27).at[k].set(1e-3)
        fd = (f(xj + e) - f(xj - e)) / 2e-3
        np.testing.assert_allclose(g[k], fd, rtol=0.05, atol=2e-4)


def _sphere(n=400, r=0.1, c=(0.0, 0.0, 0.0)):
    """A unit-normal point sphere: vertices (n, 3) and outward normals (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    nrm = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)
    return jnp.asarray(np.asarray(c) + r * nrm, jnp.float32), jnp.asarray(nrm, jnp.float32)


def test_scene_penetration_depth_and_gradient_move_the_body_off():
    from sdjax.tasks.human import nearest_vertex_signed_distance, scene_penetration_loss

    v, n = _sphere()
    # scene points: 3 inside the r = 0.1 sphere (0.04 / 0.06 / 0.07 from the centre), 2 outside
    pts = jnp.array([[0.04, 0, 0], [0, 0.06, 0], [0, 0, -0.07], [0.3, 0, 0], [0, 0, 0.5]], jnp.float32)
    s = np.asarray(nearest_vertex_signed_distance(pts, v, n))
    assert np.all(s[:3] > 0) and np.all(s[3:] < 0)
    # the nearest lattice vertex is within the lattice spacing of the true closest point
    np.testing.assert_allclose(s, [0.06, 0.04, 0.03, -0.2, -0.4], atol=0.012)
    loss = scene_penetration_loss(v, n, pts, near_points=4)  # the point at z = 0.5 is not among the 4 nearest
    np.testing.assert_allclose(loss, s[:3].mean(), rtol=1e-5)
    # outside points only: zero loss, zero gradient
    assert float(scene_penetration_loss(v, n, pts[3:])) == 0.0
    # the point at x = 0.04 leaves through the nearest surface (x = 0.1) when the sphere moves along -x: depth
    # = 0.06 + shift_x, so d loss / d shift_x = 1 and descent moves the body off the point
    f = lambda t: scene_penetration_loss(v + t, n, pts[:1])
    g = np.asarray(jax.grad(f)(jnp.zeros(3)))
    assert 0.9 < g[0] < 1.01 and np.all(np.abs(g[1:]) < 0.2)
    # ... and matches central finite differences where the nearest vertex does not change
    e = 1e-3
    fd = (f(jnp.array([e, 0, 0])) - f(jnp.array([-e, 0, 0]))) / (2 * e)
    np.testing.assert_allclose(g[0], fd, rtol=1e-2)


def test_pose_objective_scene_point_term_is_off_by_default_and_adds_when_weighted():
    from sdjax.tasks.human import HumanGuidanceWeights, scene_penetration_loss

    body = load_builtin_body()
    v, n = builtin_vertices(body, jnp.asarray(standing_pose()))
    ci = jnp.asarray(np.nonzero(np.asarray(body.contact_mask))[0])
    sdf = _floor_sdf(16, align=True)
    # a "seat edge" of points through the torso, 1.2 m up: inside the body by the paper's test
    pts = jnp.asarray(np.stack([np.linspace(-0.3, 0.3, 31), np.zeros(31), np.full(31, 1.2)], 1), jnp.float32)
    base = pose_objective(v, n, ci, sdf, pts)
    w = HumanGuidanceWeights(scene_points=2.0)
    extra = scene_penetration_loss(v, n, pts)
    assert float(extra) > 0.02
    np.testing.assert_allclose(pose_objective(v, n, ci, sdf, pts, w), base + 2.0 * extra, rtol=1e-5)
    # room_points replaces the points of the scene-point term only (A7 keeps pts): room points far away add nothing
    far = pts + jnp.array([5.0, 0.0, 0.0])
    np.testing.assert_allclose(pose_objective(v, n, ci, sdf, pts, w, room_points=far), base, rtol=1e-6)


def test_contact_near_takes_a7_over_the_room_points_nearest_the_body():
    from sdjax.tasks.human import HumanGuidanceWeights
    from sdjax.tasks.human.objectives import nearest_scene_points

    body = load_builtin_body()
    v, n = builtin_vertices(body, jnp.asarray(standing_pose()))
    ci = jnp.asarray(np.nonzero(np.asarray(body.contact_mask))[0])
    sdf = _floor_sdf(16, align=True)
    # a dense floor grid of room points (2 cm spacing) under the body, and a sparse "guide subset" of it
    g = np.arange(-0.5, 0.5, 0.02)
    floor_z = float(np.asarray(v)[:, 2].min()) - 0.05
    room = np.stack(np.meshgrid(g, g, [floor_z], indexing="ij"), -1).reshape(-1, 3)
    room = jnp.asarray(np.concatenate([room, [[4.0, 4.0, 4.0]]]), jnp.float32)  # + one far point
    sparse = room[::97]
    # the k nearest the centroid: the far point is left out, and the choice matches a brute-force sort
    c = np.asarray(v).mean(0)
    near = np.asarray(nearest_scene_points(v, room, 300))
    want = np.asarray(room)[np.argsort(((np.asarray(room) - c) ** 2).sum(1))[:300]]
    assert {tuple(p) for p in near} == {tuple(p) for p in want} and not np.any(near[:, 0] > 3)
    w0, wn = HumanGuidanceWeights(contact=1.0, collision=0.0), HumanGuidanceWeights(contact=1.0, collision=0.0,
                                                                                     contact_near=2000)
    a7_dense = contact_loss(v[ci], n[ci], room)
    # off (the default): A7 over the given (sparse) guide points; on: over the room points nearest the body, the
    # dense cloud's A7, which the sparse subset overestimates
    np.testing.assert_allclose(pose_objective(v, n, ci, sdf, sparse, w0, room_points=room),
                               contact_loss(v[ci], n[ci], sparse), rtol=1e-6)
    np.testing.assert_allclose(pose_objective(v, n, ci, sdf, sparse, wn, room_points=room), a7_dense, rtol=1e-6)
    assert float(a7_dense) < 0.8 * float(contact_loss(v[ci], n[ci], sparse))
