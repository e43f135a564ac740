"""evals/grasp_data_penetration.py: the kept fractions per penetration limit, on a hand-made set of depths."""

from __future__ import annotations

import numpy as np
from grasp_data_penetration import penetration_table


def test_penetration_table_counts_the_grasps_each_limit_keeps():
    pen = np.array([1.0, 4.0, 6.0, 12.0, 30.0, 2.0])
    names = np.array(["a", "a", "a", "b", "b", "c"])
    rows = penetration_table(pen, names, limits=(5.0, 12.0))
    assert rows[0] == {"limit_mm": 5.0, "kept": 0.5, "grasps_kept": 3, "min_kept_per_object": 0,
                       "objects_with_none": 1}  # b keeps none at 5 mm
    assert rows[1]["grasps_kept"] == 5 and rows[1]["min_kept_per_object"] == 1 and rows[1]["objects_with_none"] == 0
