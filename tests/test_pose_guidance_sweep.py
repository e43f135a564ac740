"""evals/pose_guidance_sweep.py: the sweep forwards each weight, keeps one unguided row, and renders its table."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evals"))


def test_sweep_rows_forward_weights_and_render():
    from pose_guidance_sweep import KEYS, sweep_rows

    from experiments.pose_scenes import render_sweep

    seen = []

    def fake_evaluate(ns):
        seen.append((ns.scene_point_weight, ns.samples))
        base = {k: 0.5 for k in KEYS}
        return {"without_guidance": {**base, "contact": 0.25},
                "with_guidance": {**base, "contact": 0.25 + ns.scene_point_weight, "extra": 1}}

    unguided, rows = sweep_rows(fake_evaluate, [0.0, 0.3], {"samples": 7})
    assert seen == [(0.0, 7), (0.3, 7)]
    assert unguided["contact"] == 0.25 and set(unguided) == set(KEYS)
    assert [r["scene_point_weight"] for r in rows] == [0.0, 0.3] and rows[1]["contact"] == 0.55
    assert "extra" not in rows[0]
    md = render_sweep({"without_guidance": unguided, "rows": rows, "command": "c", "machine": "cpu",
                       "date": "d", "checkpoint": "ck", "train_step": 1, "samples_per_room": 7})
    assert "| A6 + A7 (paper) |" in md and "| A6 + A7 + scene points x 0.3 |" in md
    assert md.count("\n|") == 5  # header, rule, unguided, two weights
