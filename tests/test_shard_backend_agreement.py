"""evals/shard_backend_agreement.py: the stratified sample and the folder estimate against closed forms, and the
script on a shard of C MuJoCo verdicts, which C MuJoCo must reproduce exactly on the unpadded scene."""

from __future__ import annotations

import json

import numpy as np
import pytest


def test_stratified_sample_takes_each_stratum_without_repeats():
    from shard_backend_agreement import stratified_sample

    ok = np.zeros(50, bool)
    ok[[3, 7, 9]] = True
    s = stratified_sample(ok, 5, seed=0)
    assert s["mjx_pass"].tolist() == [3, 7, 9]  # a stratum smaller than asked: all of it
    assert len(s["mjx_fail"]) == 5 and len(set(s["mjx_fail"].tolist())) == 5 and not ok[s["mjx_fail"]].any()
    assert (np.diff(s["mjx_fail"]) > 0).all()
    assert stratified_sample(ok, 5, seed=0)["mjx_fail"].tolist() == s["mjx_fail"].tolist()  # fixed seed


def test_folder_estimate_weights_the_strata():
    from shard_backend_agreement import folder_estimate

    e = folder_estimate(0.2, 0.9, 0.1, 100, 100)
    assert e["c_pass_rate"] == pytest.approx(0.2 * 0.9 + 0.8 * 0.1)
    assert e["agreement"] == pytest.approx(0.2 * 0.9 + 0.8 * 0.9)
    half = 1.96 * np.sqrt(0.04 * 0.09 / 100 + 0.64 * 0.09 / 100)
    assert e["c_pass_rate_95"] == pytest.approx([0.26 - half, 0.26 + half])
    same = folder_estimate(0.3, 1.0, 0.0, 10, 10)  # identical verdicts: agreement 1, no sampling error
    assert same["agreement"] == 1.0 and same["c_pass_rate"] == pytest.approx(0.3)
    assert same["c_pass_rate_95"] == pytest.approx([0.3, 0.3])


def test_script_reproduces_c_mujoco_verdicts_of_the_shipped_small_dataset(tmp_path):
    """Rows of the shipped small dataset (C MuJoCo verdicts, unpadded scenes) stored as a shard: re-testing them
    unpadded in C MuJoCo must give every stored verdict back."""
    import shard_backend_agreement as sba

    from sdjax.data import grasp_dataset as gd
    from sdjax.synth import save_shard
    from sdjax.synth._pipeline import ObjectShard

    d = gd.load_grasp_dataset("assets/grasps_small/grasps.npz")
    m = d.object_name == "contactdb+cube_small"
    q, ok = d.qpos[m], d.success_scenediffuser[m]
    rows = np.concatenate([np.flatnonzero(ok)[:3], np.flatnonzero(~ok)[:3]])
    q, ok = q[rows], ok[rows]
    n = len(q)
    s = ObjectShard(name="contactdb+cube_small", qpos=q, energy=np.zeros(n), success_scenediffuser=ok,
                    success_strict=np.zeros(n, bool), init_penetration=np.zeros(n), strict_tested=np.zeros(n, bool),
                    batches=1, synth_s=0.0, sim_s=0.0, settings="x")
    (tmp_path / "parts").mkdir()
    save_shard(tmp_path / "parts" / "contactdb__cube_small.npz", s)
    out = tmp_path / "agree.json"
    assert sba.main(["--parts", str(tmp_path / "parts"), "--per-stratum", "3", "--scenes", "unpadded",
                     "--workers", "1", "--out", str(out)]) == 0
    (r,) = json.loads(out.read_text())["runs"]
    assert r["candidates"] == 6 and r["mjx_pass_rate"] == 0.5 and r["sample"] == {"mjx_pass": 3, "mjx_fail": 3}
    u = r["scenes"]["unpadded"]
    assert u["c_pass_given_mjx_pass"] == 1.0 and u["c_pass_given_mjx_fail"] == 0.0 and u["agreement"] == 1.0
