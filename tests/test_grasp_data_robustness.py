"""evals/grasp_data_robustness.py: which validated rows it draws, and the pass-rate table per noise level."""

from __future__ import annotations

import numpy as np
from grasp_data_robustness import pass_table, pick_rows


def test_pick_rows_draws_only_validated_rows_up_to_the_cap_per_object():
    names = np.array(["a"] * 5 + ["b"] * 3 + ["c"] * 2)
    ok = np.array([1, 1, 1, 0, 1, 0, 1, 0, 0, 0], bool)  # c has no validated row
    rows = pick_rows(names, ok, per_object=2, seed=0)
    assert ok[rows].all() and len(set(rows.tolist())) == len(rows)
    assert (names[rows] == "a").sum() == 2 and (names[rows] == "b").sum() == 1 and "c" not in names[rows]
    np.testing.assert_array_equal(rows, pick_rows(names, ok, per_object=2, seed=0))  # deterministic in the seed


def test_pass_table_scales_the_stds_and_rates_each_level_alone():
    success = np.array([1, 1, 1, 0, 1, 0, 0, 0], bool)
    level_of = np.repeat([0.0, 2.0], 4)
    rows = pass_table(success, level_of, [0.0, 2.0], trans_mm=2.0, joint_rad=0.05)
    assert rows[0] == {"level": 0.0, "trans_std_mm": 0.0, "joint_std_rad": 0.0, "grasps": 4, "pass_rate": 0.75}
    assert rows[1]["trans_std_mm"] == 4.0 and rows[1]["joint_std_rad"] == 0.1 and rows[1]["pass_rate"] == 0.25


def test_pass_table_adds_the_refined_rate_of_the_same_rows():
    success = np.array([1, 0, 0, 0, 1, 0, 0, 0], bool)
    refined = np.array([1, 1, 0, 0, 1, 1, 1, 0], bool)
    level_of = np.repeat([0.0, 1.0], 4)
    rows = pass_table(success, level_of, [0.0, 1.0], trans_mm=2.0, joint_rad=0.05, refined=refined)
    assert [r["pass_rate"] for r in rows] == [0.25, 0.25]
    assert [r["pass_rate_refined"] for r in rows] == [0.5, 0.75]
    assert "pass_rate_refined" not in pass_table(success, level_of, [0.0], trans_mm=2.0, joint_rad=0.05)[0]
