"""evals/pose_guidance_sweep.py: settings parse to evaluate() arguments, one unguided row, a rendered table."""

from __future__ import annotations

import pytest


def test_parse_setting_defaults_overrides_and_errors():
    from pose_guidance_sweep import parse_setting

    paper = parse_setting("paper")
    assert paper == {"guide_units": "normalised", "guide_mode": "div_var", "scale": 2.5, "collision_weight": 1.0,
                     "contact_weight": 0.02, "scene_point_weight": 0.0, "guide_joint_bounds": False, "contact_near": 0,
                     "contact_margin": 0.0}
    s = parse_setting("units=physical, mode=normal,scale=1000,contact=0.1")
    assert s == {**paper, "guide_units": "physical", "guide_mode": "normal", "scale": 1000.0, "contact_weight": 0.1}
    assert parse_setting("joints=bounded")["guide_joint_bounds"] is True
    assert parse_setting("near=2048")["contact_near"] == 2048
    assert parse_setting("margin=0.01")["contact_margin"] == 0.01
    for bad, msg in (("units=metres", "units must be"), ("joints=yes", "joints must be"), ("scale=-1", ">= 0"),
                     ("lambda=2", "keys"),
                     ("contact=x", "needs a number"), ("near=1.5", "needs an integer"), ("near=-1", ">= 0"),
                     ("scale", "key=value")):
        with pytest.raises(ValueError, match=msg):
            parse_setting(bad)


def test_sweep_rows_forward_settings_and_render():
    from pose_guidance_sweep import KEYS, parse_setting, sweep_rows

    from experiments.pose_scenes import render_sweep

    seen = []

    def fake_evaluate(ns):
        seen.append((ns.guide_units, ns.contact_weight, ns.samples))
        base = {k: 0.5 for k in KEYS}
        return {"without_guidance": {**base, "contact": 0.25},
                "with_guidance": {**base, "contact": 0.25 + ns.contact_weight, "extra": 1}}

    settings = [parse_setting("paper"), parse_setting("units=physical,contact=0.3,joints=bounded")]
    unguided, rows = sweep_rows(fake_evaluate, settings, {"samples": 7})
    assert seen == [("normalised", 0.02, 7), ("physical", 0.3, 7)]
    assert unguided["contact"] == 0.25 and set(unguided) == set(KEYS)
    assert rows[1]["contact"] == 0.55 and rows[1]["guide_units"] == "physical" and "extra" not in rows[0]
    md = render_sweep({"without_guidance": unguided, "rows": rows, "command": "c", "machine": "cpu",
                       "date": "d", "checkpoint": "ck", "train_step": 1, "samples_per_room": 7})
    assert "| paper (A6 + A7) |" in md and "| A6 + A7, units physical, alpha_2 0.3, joints bounded |" in md
    assert md.count("\n|") == 5  # header, rule, unguided, two settings
    # an older run's rows hold only the scene-point weight; lambda and alphas come from the record
    old = render_sweep({"without_guidance": unguided, "rows": [{**rows[0], "scene_point_weight": 0.3}],
                        "scale": 2.5, "alpha_contact": 0.02})
    assert "| A6 + A7, scene points x 0.3 |" in old
