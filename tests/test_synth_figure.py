"""``sdjax-synth --figure``: the validated grasps of a dataset drawn one per object (offscreen PNG)."""

from pathlib import Path

import numpy as np
import pytest

from sdjax.cli.synth import dataset_figure
from sdjax.data import grasp_dataset as gd

SMALL = Path(__file__).resolve().parents[1] / "assets/grasps_small/grasps.npz"


def test_figure_draws_validated_grasps_only(tmp_path, monkeypatch):
    ds = gd.load_grasp_dataset(SMALL)
    ok = np.asarray(ds.success_scenediffuser)
    drawn = {}

    def fake_grid(res, out_path, **kw):  # record what would be drawn; the real drawing follows
        drawn.update(res)

    import sdjax.viz.figures as figures

    monkeypatch.setattr(figures, "grasp_grid", fake_grid)
    assert dataset_figure(SMALL, tmp_path / "x.png", n=3)
    names = sorted(set(ds.object_name[ok].tolist()))
    got = list(drawn["object_name"])
    assert len(set(got)) == 3 and got[0] == names[0] and got[-1] == names[-1] and got == sorted(got)
    for q, o in zip(drawn["qpos"], drawn["object_name"]):  # every drawn row is a validated grasp of its object
        rows = np.flatnonzero((ds.object_name == o) & ok)
        assert np.any(np.all(ds.qpos[rows] == q, axis=1))
    monkeypatch.undo()
    out = tmp_path / "grid.png"
    assert dataset_figure(SMALL, out, n=2)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_figure_without_validated_grasps(tmp_path):
    ds = gd.load_grasp_dataset(SMALL)
    none = ds.replace(success_scenediffuser=np.zeros(len(ds.qpos), bool))
    p = gd.save_grasp_dataset(tmp_path / "none.npz", none)
    assert dataset_figure(p, tmp_path / "x.png") is False and not (tmp_path / "x.png").exists()
    rotated = ds.replace(object_rot_mat=np.tile(np.diag([1.0, -1.0, -1.0]), (len(ds.qpos), 1, 1)))
    p = gd.save_grasp_dataset(tmp_path / "rot.npz", rotated)
    with pytest.raises(ValueError, match="object frame"):
        dataset_figure(p, tmp_path / "y.png")
