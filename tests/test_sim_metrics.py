"""Grasp metrics on hand-made cases with closed-form answers."""

import numpy as np
import pytest

from sdjax.tasks.grasp_metrics import diversity, grasp_metrics, ksigma_success, penetration_depth, success_rate


def test_success_and_ksigma():
    mu, sigma = np.zeros(24), np.ones(24)
    q = np.zeros((4, 24))
    q[1, 3] = 1.5  # inside 2 sigma, not 1
    q[2, 0] = -2.5  # inside 3 sigma only
    q[3, 5] = 9.0  # outside all
    s = np.array([True, False, True, True])
    assert success_rate(s) == 0.75
    k = ksigma_success(q, s, mu, sigma)
    assert k[1] == {"rate": 1.0, "n": 1}
    assert k[2] == {"rate": 0.5, "n": 2}
    assert k[3]["n"] == 3 and abs(k[3]["rate"] - 2 / 3) < 1e-12
    empty = ksigma_success(q[3:], s[3:], mu, sigma)
    assert empty[1]["n"] == 0 and np.isnan(empty[1]["rate"])
    assert np.isnan(success_rate(np.zeros(0, bool)))
    with pytest.raises(ValueError, match="joints"):
        ksigma_success(q[:, :20], s, mu, sigma)


def test_diversity_population_std_skips_failed_objects():
    q = np.zeros((5, 24))
    q[0, :] = 1.0
    q[1, :] = 3.0  # object a successes: std = 1 on every joint
    q[2, :] = 100.0  # object a failure: ignored
    names = np.array(["a", "a", "a", "b", "b"])
    s = np.array([True, True, False, False, False])  # object b has no success: skipped
    assert diversity(q, s, names) == pytest.approx(1.0)
    m = grasp_metrics(q, s, names, penetration=np.array([0.002, 0.004, 0.5, 0.1, 0.1]))
    assert m["penetration_mm"] == pytest.approx(3.0)
    assert m["per_object"]["b"]["success_rate"] == 0.0 and np.isnan(m["per_object"]["b"]["penetration_mm"])


def test_penetration_depth_nearest_point_rule():
    # object: points on the plane z = 0 with outward normal +z (object below)
    g = np.linspace(-0.05, 0.05, 21)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    obj = np.concatenate([pts, np.zeros((len(pts), 1))], 1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(obj), 1))
    hand = np.array([[[0.0, 0.0, -0.01], [0.0, 0.0, 0.02]],  # 1 cm inside
                     [[0.0, 0.0, 0.03], [0.0, 0.0, 0.02]]])  # outside: 2 cm clearance
    d = penetration_depth(hand, obj, nrm)
    np.testing.assert_allclose(d, [0.01, -0.02], atol=1e-6)


def test_penetration_depth_equals_a_brute_force_nearest_point_search():
    rng = np.random.default_rng(0)
    obj = rng.normal(size=(500, 3)) * 0.05
    nrm = obj / np.linalg.norm(obj, axis=1, keepdims=True)
    hand = rng.normal(size=(7, 40, 3)) * 0.06
    d2 = np.sum((hand[:, :, None, :] - obj[None, None]) ** 2, -1)
    i = np.argmin(d2, axis=-1)
    diff = obj[i] - hand
    sign = np.where(np.sum(diff * nrm[i], -1) > 0, 1.0, -1.0)
    ref = np.max(sign * np.linalg.norm(diff, axis=-1), axis=1)
    np.testing.assert_allclose(penetration_depth(hand, obj, nrm), ref, atol=1e-12)
    assert penetration_depth(np.zeros((0, 5, 3)), obj, nrm).shape == (0,)


def test_sdf_penetration_depth_matches_the_box_closed_form_where_the_nearest_point_rule_overstates():
    """A 6 x 4 x 10 cm box: the SDF depth is the closed form; a point 1 cm outside next to an edge, whose nearest
    surface sample lies across the edge on the top face, counts as 1 cm inside by the nearest-point rule."""
    import trimesh

    from sdjax.data.sdf import build_sdf_grid
    from sdjax.tasks.grasp_metrics import sdf_penetration_depth

    half = np.array([0.03, 0.02, 0.05])
    box = trimesh.creation.box(extents=2 * half)
    grid = build_sdf_grid(box.vertices, box.faces, n=48)
    hand = np.array([[[0.0, 0.0, 0.045], [0.0, 0.0, 0.2]],    # 5 mm below the top face
                     [[0.02, 0.0, 0.0], [0.0, 0.1, 0.0]],     # 10 mm inside the +x face
                     [[0.0, 0.0, 0.08], [0.1, 0.0, 0.0]]])    # outside: 3 cm clear of the top
    np.testing.assert_allclose(sdf_penetration_depth(hand, grid), [0.005, 0.01, -0.03], atol=1e-3)
    # the top face sampled densely, the side faces sparsely (as a 4096-point cloud samples a tall thin edge)
    g = np.linspace(-1.0, 1.0, 41)
    top = np.stack(np.meshgrid(half[0] * g, half[1] * g), -1).reshape(-1, 2)
    obj = np.concatenate([np.c_[top, np.full(len(top), half[2])], [[half[0], 0.0, -0.04]]])
    nrm = np.concatenate([np.tile([0.0, 0.0, 1.0], (len(top), 1)), [[1.0, 0.0, 0.0]]])
    edge = np.array([[[half[0] + 0.01, 0.0, half[2] - 0.001]]])  # 1 cm outside the +x face, 1 mm below the top
    assert penetration_depth(edge, obj, nrm)[0] == pytest.approx(np.hypot(0.01, 0.001), abs=1e-9)
    assert sdf_penetration_depth(edge, grid)[0] == pytest.approx(-0.01, abs=1e-3)
