"""``sdjax-eval grasp`` (sdjax.cli.eval_grasp): file readers, name resolution, and an end-to-end C MuJoCo run."""

from __future__ import annotations

import argparse
import json
import pickle

import numpy as np
import pytest
import trimesh
from _grasp_cases import close_grasp, cylinder_object, get_hand, opened

from sdjax.cli import eval_grasp
from sdjax.data.grasp_dataset import matrix_to_rot6d_np, rot6d_to_matrix_np


def _parse(argv):
    p = argparse.ArgumentParser()
    eval_grasp.add_arguments(p)
    return p.parse_args(argv)


def test_read_npz_rotated_object_returns_object_frame(tmp_path):
    rng = np.random.default_rng(0)
    Rh = rot6d_to_matrix_np(rng.normal(size=(5, 6)))  # proper rotations (Gram-Schmidt)
    q = np.concatenate([rng.normal(size=(5, 3)) * 0.1, matrix_to_rot6d_np(Rh), rng.normal(size=(5, 24))], axis=1)
    th = 0.7
    Ro = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    world = q.copy()
    world[:, :3] = q[:, :3] @ Ro.T
    world[:, 3:9] = matrix_to_rot6d_np(Ro @ rot6d_to_matrix_np(q[:, 3:9]))
    np.savez(tmp_path / "g.npz", qpos=world, object_name=np.array(["ycb+baseball"] * 5),
             object_rot_mat=np.broadcast_to(Ro, (5, 3, 3)))
    got, names = eval_grasp.read_grasps_file(tmp_path / "g.npz")
    np.testing.assert_allclose(got, q, atol=1e-9)
    assert names.tolist() == ["ycb+baseball"] * 5
    np.savez(tmp_path / "bad.npz", qpos=q)
    with pytest.raises(ValueError, match="object_name"):
        eval_grasp.read_grasps_file(tmp_path / "bad.npz")


def test_read_res_diffuser_pkl_and_names(tmp_path):
    res = {"method": "diffuser", "desc": "", "sample_qpos": {"contactdb+alarm_clock": np.zeros((3, 33)),
                                                             "ycb+pear": np.ones((2, 33))}}
    with open(tmp_path / "res_diffuser.pkl", "wb") as f:
        pickle.dump(res, f)
    q, names = eval_grasp.read_grasps_file(tmp_path / "res_diffuser.pkl")
    assert q.shape == (5, 33) and names.tolist() == ["contactdb+alarm_clock"] * 3 + ["ycb+pear"] * 2
    with open(tmp_path / "x.pkl", "wb") as f:
        pickle.dump({"qpos": 1}, f)
    with pytest.raises(ValueError, match="sample_qpos"):
        eval_grasp.read_grasps_file(tmp_path / "x.pkl")
    assert eval_grasp.resolve_object_name("ycb+pear") == "ycb+pear"
    assert eval_grasp.resolve_object_name("baseball") == "ycb+baseball"
    assert eval_grasp.resolve_object_name("cylinder_medium") == "contactdb+cylinder_medium"
    assert eval_grasp.resolve_object_name("contactdb+alarm_clock").startswith("sub_alarm_clock_")
    with pytest.raises(ValueError, match="unknown object"):
        eval_grasp.resolve_object_name("teapot")
    with pytest.raises(ValueError, match="ambiguous"):
        eval_grasp.resolve_object_name("hammer")  # ycb+hammer and contactdb+hammer (a substitute)


def test_cli_end_to_end_on_hand_made_grasps(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SDJAX_CACHE", str(tmp_path / "cache"))
    hand, obj = get_hand(), cylinder_object()
    closed = close_grasp(hand, obj)
    mesh = trimesh.Trimesh([v for v in obj.hulls[0][0]], obj.hulls[0][1])
    mesh.export(tmp_path / "cyl.stl")
    assert mesh.is_watertight and abs(mesh.volume - obj.volume) < 1e-9
    np.savez(tmp_path / "grasps.npz", qpos=np.stack([closed, opened(closed)]), object_name=np.array(["cyl", "cyl"]))
    out = tmp_path / "eval.json"
    rec = eval_grasp.run(_parse([str(tmp_path / "grasps.npz"), "--sim", "mujoco", "--workers", "1",
                                 "--object-mesh", str(tmp_path / "cyl.stl"), "--out", str(out)]))
    printed = capsys.readouterr().out
    saved = json.loads(out.read_text())
    assert saved["grasps"]["success"] == [True, False] == rec["grasps"]["success"]
    assert saved["metrics"]["success_rate"] == 0.5 and saved["machine"] and saved["command"]
    assert saved["metrics"]["per_object"]["cyl"]["n"] == 2
    assert "50.00" in printed and "scenediffuser" in printed
    # penetration (hand model surface points, nearest-point rule) is averaged over the successful grasp only, in mm
    pen = saved["grasps"]["penetration_m"]
    assert np.isfinite(pen).all()
    assert saved["metrics"]["penetration_mm"] == pytest.approx(1000.0 * pen[0])


def test_protocol_option_takes_variants_and_rejects_bad_ones(capsys):
    assert _parse(["g.npz", "--protocol", "scenediffuser:substeps=20"]).protocol == "scenediffuser:substeps=20"
    with pytest.raises(SystemExit):
        _parse(["g.npz", "--protocol", "scenediffuser:substep=20"])
    assert "override 'substep=20' must be FIELD=VALUE" in capsys.readouterr().err
