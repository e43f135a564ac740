"""evals/grasp_depth_links.py: the links the guidance mask fixes, the per-link split of a grasp's max depth (hand-made
depths), and the per-point depths against the results' own penetration metric on shipped grasps."""

from __future__ import annotations

import numpy as np
import pytest
from grasp_depth_links import depth_split, fixed_links, point_depths, summarize

from sdjax.robots import build_kinematics, load_hand


@pytest.fixture(scope="module")
def kin():
    return build_kinematics(load_hand("shadowhand"))


def test_the_guidance_mask_fixes_exactly_the_forearm_wrist_and_palm(kin):
    fixed = fixed_links(kin)
    assert {n for n, f in zip(kin.link_names, fixed) if f} == {"forearm", "wrist", "palm"}


def test_depth_split_takes_each_group_max_and_the_deepest_points_link():
    point_link = np.array([0, 0, 1, 2])  # link 0 fixed, links 1 and 2 fingers
    fixed = np.array([True, False, False])
    depth = np.array([[0.004, -0.01, 0.002, 0.001],    # deepest on the fixed link
                      [-0.02, -0.03, 0.001, 0.006]])   # deepest on link 2
    s = depth_split(depth, point_link, fixed)
    np.testing.assert_allclose(s["max"], [0.004, 0.006])
    np.testing.assert_allclose(s["max_fixed"], [0.004, -0.02])
    np.testing.assert_allclose(s["max_moved"], [0.002, 0.006])
    assert s["on_fixed"].tolist() == [True, False] and s["link"].tolist() == [0, 2]
    out = summarize(s, np.array(["a", "b"]), ["palm", "ff", "th"])
    assert out["share_deepest_on_fixed_link"] == 0.5 and out["deepest_links"] == {"palm": 1, "th": 1}
    assert out["mean_max_depth_mm"] == pytest.approx(5.0)
    assert out["per_object"]["a"]["share_deepest_on_fixed_link"] == 1.0


def test_the_max_of_the_point_depths_is_the_results_penetration(kin):
    from experiments.grasp_multidex import grasp_penetration

    g = np.load("assets/grasps_small/grasps.npz")
    names = g["object_name"].astype(str)
    sel = np.nonzero(names == "contactdb+cube_small")[0][:6]
    d = point_depths(kin, g["qpos"][sel], names[sel])
    assert d.shape == (6, len(np.asarray(kin.point_link)))
    ref = grasp_penetration(kin, g["qpos"][sel], names[sel], ["contactdb+cube_small"])
    np.testing.assert_allclose(d.max(axis=1), ref, atol=1e-9)
