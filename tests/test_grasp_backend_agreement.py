"""evals/grasp_backend_agreement.py: verdict agreement of two sdjax-eval grasp records, by hand-made records."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "evals"))
import grasp_backend_agreement as gba  # noqa: E402


def _rec(sim, success, names=("a", "a", "b", "b"), protocol="scenediffuser_rigid"):
    return {"sim": sim, "machine": "cpu", "protocol": protocol, "seconds": 1.0,
            "grasps": {"object_name": list(names), "success": list(success)}}


def test_agreement_counts_and_per_object(tmp_path):
    r = gba.compare(_rec("mjx", [True, True, False, True]), _rec("mujoco", [True, False, False, False]))
    assert r["agreement"] == 0.5 and r["success_a"] == 0.75 and r["success_b"] == 0.25
    assert r["a_only"] == 0.5 and r["b_only"] == 0.0
    assert r["per_object"] == {"a": {"grasps": 2, "agreement": 0.5, "success_a": 1.0, "success_b": 0.5},
                               "b": {"grasps": 2, "agreement": 0.5, "success_a": 0.5, "success_b": 0.0}}
    fa, fb, out = tmp_path / "m.json", tmp_path / "c.json", tmp_path / "agree.json"
    fa.write_text(json.dumps(_rec("mjx", [True] * 4)))
    fb.write_text(json.dumps(_rec("mujoco", [True] * 4)))
    assert gba.main([str(fa), str(fb), "--out", str(out)]) == 0
    assert gba.main([str(fa), str(fb), "--out", str(out)]) == 0  # the same pair again replaces its row
    rows = json.loads(out.read_text())["rows"]
    assert len(rows) == 1 and rows[0]["agreement"] == 1.0


def test_refuses_records_of_other_grasps():
    with pytest.raises(ValueError, match="not of the same grasps"):
        gba.compare(_rec("mjx", [True] * 4), _rec("mujoco", [True] * 4, names=("a", "b", "b", "b")))
    with pytest.raises(ValueError, match="different protocols"):
        gba.compare(_rec("mjx", [True] * 4), _rec("mujoco", [True] * 4, protocol="scenediffuser"))
