"""evals/grasp_depth_links.py: the links the guidance mask fixes, the per-link split of a grasp's max depth (hand-made
depths), and the per-point depths against the results' own penetration metric on shipped grasps."""

from __future__ import annotations

import numpy as np
import pytest
from grasp_depth_links import depth_split, fixed_links, hand_surface_points, point_depths, summarize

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
    d = point_depths(hand_surface_points(kin, g["qpos"][sel]), names[sel])
    assert d.shape == (6, len(np.asarray(kin.point_link)))
    ref = grasp_penetration(kin, g["qpos"][sel], names[sel], ["contactdb+cube_small"])
    np.testing.assert_allclose(d.max(axis=1), ref, atol=1e-9)


def test_both_depths_from_one_hand_fk_equal_each_rule_alone(kin):
    from experiments.grasp_multidex import grasp_penetration, grasp_penetration_sdf, grasp_penetrations

    g = np.load("assets/grasps_small/grasps.npz")
    names = g["object_name"].astype(str)
    objs = ["contactdb+cube_small", "contactdb+cylinder_small"]
    sel = np.concatenate([np.nonzero(names == o)[0][:3] for o in objs])[[0, 3, 1, 4, 2, 5]]  # objects interleaved
    pen, pen_sdf = grasp_penetrations(kin, g["qpos"][sel], names[sel], objs)
    np.testing.assert_allclose(pen, grasp_penetration(kin, g["qpos"][sel], names[sel], objs), atol=1e-9)
    np.testing.assert_allclose(pen_sdf, grasp_penetration_sdf(kin, g["qpos"][sel], names[sel], objs), atol=1e-9)
    assert not np.allclose(pen, pen_sdf)  # two rules, two answers: neither array is the other's copy
    assert all(len(a) == 0 for a in grasp_penetrations(kin, g["qpos"][:0], names[:0], objs))


def test_render_grasp_reports_both_depth_rules_and_the_sdf_goal_line():
    import render_grasp as rg

    def f(lam, np_mm, sdf_mm):
        obj = {"mean_max_depth_mm": np_mm, "mean_max_depth_sdf_mm": sdf_mm}
        return {"path": f"x/s_{lam}.npz", "guidance_scale": lam, "grasps": 2, "mean_max_depth_mm": np_mm,
                "mean_max_depth_sdf_mm": sdf_mm, "share_overstated_by_5mm": 0.5, "false_inside_points": 7,
                "false_inside_points_in_a_hull": 0, "share_deepest_on_fixed_link": 0.1,
                "mean_max_depth_fixed_links_mm": -3.0, "mean_max_depth_finger_links_mm": 8.0,
                "per_object": {"can": obj, "ball": {"mean_max_depth_mm": 4.0, "mean_max_depth_sdf_mm": 3.9}}}

    rec = {"machine": "cpu", "date": "d", "command": "c", "fixed_links": ["palm"],
           "files": {"rr_0": f(0.0, 12.0, 5.0), "rr_0.1": f(0.1, 11.0, 4.0)}}
    md = "\n".join(rg.depth_links_markdown(rec))
    assert "| `s_0.1.npz` | 0.1 | 2 | 11.00 | 4.00 | 50.0 | 7 (0) | 10.0 | -3.00 | 8.00 |" in md
    assert "differ by more than 2 mm (mean) on can; on the other 1 objects by at most 0.10 mm" in md
    assert "Guidance (`rr_0` -> `rr_0.1`): nearest-point depth 12.00 -> 11.00 mm, SDF depth 5.00 -> 4.00 mm" in md
    m = {"success_1sigma": 0.5, "success_2sigma": 0.5, "success_3sigma": 0.5, "success_all": 0.5,
         "diversity_rad": 0.2, "penetration_mm": 12.0, "mean_penetration_all_mm": 12.0, "grasps": 4}
    goal = {"machine": "h100", "guidance_scale": 0.1, "scenediffuser": {
        "without_guidance": {**m, "penetration_sdf_mm": 5.0},
        "with_guidance": {**m, "success_all": 0.48, "penetration_sdf_mm": 4.0}}}
    g = "\n".join(rg.goals_markdown(goal))
    assert "penetration 12.00 mm: misses < 10 mm" in g
    assert "5.00 -> 4.00 mm with guidance: meets < 10 mm; meets lower penetration at success within 3 points" in g


def test_a_headline_without_the_sdf_depth_cites_the_latest_record_of_its_checkpoint_that_has_it(tmp_path):
    import json

    import render_grasp as rg

    m = {"success_1sigma": 0.5, "success_2sigma": 0.5, "success_3sigma": 0.5, "success_all": 0.5,
         "diversity_rad": 0.2, "penetration_mm": 12.0, "mean_penetration_all_mm": 12.0, "grasps": 4}
    head = {"machine": "h100", "guidance_scale": 0.1, "step": 7, "weights": "ema",
            "scenediffuser": {"without_guidance": m, "with_guidance": m}}
    for name, step, date, sdf in (("grasp_variants_old.json", 7, "2026-01-01", 9.0),
                                  ("grasp_variants_new.json", 7, "2026-02-01", 4.0),
                                  ("grasp_variants_other_step.json", 8, "2026-03-01", 1.0)):
        r = {"machine": "cpu", "objects": ["a"], "per_object": 2, "step": step, "weights": "ema", "date": date,
             "scenediffuser": {"without_guidance": {**m, "penetration_sdf_mm": 5.0},
                               "with_guidance": {**m, "success_all": 0.45, "penetration_sdf_mm": sdf}}}
        (tmp_path / name).write_text(json.dumps(r))
    g = "\n".join(rg.goals_markdown(head, tmp_path))
    assert "the same checkpoint in `grasp_variants_new.json`" in g
    assert "5.00 -> 4.00 mm by the SDF: meets < 10 mm, misses lower penetration at success within 3 points" in g
