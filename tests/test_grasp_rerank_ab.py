"""evals/grasp_rerank_ab.py: scorers chosen on the same candidates, the union tested once, the swap counts and the
sign test (fake sampler, features and physics)."""

import types

import jax.numpy as jnp
import numpy as np
import pytest

import experiments
from experiments import grasp_multidex as gm


def test_sign_test_against_the_binomial_closed_form():
    import grasp_rerank_ab as ab

    assert ab.sign_test_p(0, 0) == 1.0
    assert ab.sign_test_p(10, 0) == pytest.approx(2 * 0.5 ** 10)
    assert ab.sign_test_p(3, 3) == pytest.approx(1.0)


def test_two_opposite_scorers_choose_disjoint_halves_and_the_union_is_tested_once(tmp_path, monkeypatch):
    import grasp_rerank_ab as ab
    import sdjax.synth as synth
    from sdjax import train
    from sdjax.synth import GraspScorer

    cfg = experiments.load_config("grasp_multidex", "demo", {})
    monkeypatch.setattr(train, "load_checkpoint", lambda ckpt: types.SimpleNamespace(cfg=cfg, step=7, weights="ema"))
    q = np.zeros((8, 33))
    q[:, 0] = [3, 1, 4, 1.5, 5, 9, 2, 6]
    q[2, 1] = 20.0  # candidate 4 of object a sits 20 mm deep, the rest 0 mm

    def fake_sample(cfg, loaded, names, n, **kw):
        assert n == 4 and kw["guidance_scale"] == 0.0  # per_object 2 x rerank_k 2
        return {"qpos": q.copy(), "object_name": np.array(["a"] * 4 + ["b"] * 4),
                "object_rot_mat": np.zeros((8, 3, 3))}

    tested = []

    def fake_physics(hand, names, qpos, object_name, protocol, backend, workers=None, **kw):
        tested.append(len(qpos))
        return qpos[:, 0] > 2.5, 0.1  # passes: 3, 4, 5, 9, 6

    monkeypatch.setattr(gm, "sample_grasps", fake_sample)
    monkeypatch.setattr(gm, "physics_test", fake_physics)
    monkeypatch.setattr(gm, "eval_objects", lambda cfg, objects: ["a", "b"])
    monkeypatch.setattr(gm, "_synth_hand", lambda name: None)
    monkeypatch.setattr(gm, "_synth_objects", lambda names: None)
    monkeypatch.setattr(synth, "batch_features", lambda sh, objs, idx, q, squeeze=False: jnp.asarray(q)[:, :1])
    monkeypatch.setattr(synth, "feature_names", lambda sh, squeeze=False: ("x",))
    # the nearest-point depth (m) of the results file and of the depth cap
    monkeypatch.setattr(gm, "grasp_penetration", lambda kin, qpos, names_, objs: qpos[:, 1] / 1000.0)
    paths = []
    for sign, name in ((1.0, "high.npz"), (-1.0, "low.npz")):
        sc = GraspScorer(mean=jnp.zeros(1), std=jnp.ones(1), weights=(jnp.full((1, 1), sign),),
                         biases=(jnp.zeros(1),), feature_names=("x",))
        paths.append(str(sc.save(tmp_path / name)))
    out = tmp_path / "ab.json"
    assert ab.main(["--ckpt", "x", "--scorers", *paths, paths[0] + "@10", "--per-object", "2", "--rerank-k", "2",
                    "--refine-steps", "0", "--out", str(out)]) == 0
    import json

    rec = json.loads(out.read_text())
    # high keeps a: 3, 4 and b: 9, 6 (all pass); low keeps a: 1, 1.5 and b: 5, 2 (one passes); high with a 10 mm
    # cap puts the 20 mm deep 4 behind the rest: a: 3, 1.5 (one passes) and b: 9, 6
    assert [r["success_all"] for r in rec["scorers"]] == [1.0, 0.25, 0.75]
    assert [r["max_depth_mm"] for r in rec["scorers"]] == [None, None, 10.0]
    # penetration: mean depth of the passing grasps (mm), and over all kept ones
    assert [r["penetration_mm"] for r in rec["scorers"]] == pytest.approx([5.0, 0.0, 0.0])
    assert [r["mean_depth_all_mm"] for r in rec["scorers"]] == pytest.approx([5.0, 0.0, 0.0])
    assert tested == [8] and rec["tested"] == 8  # disjoint selections: the union is every candidate, tested once
    pair = rec["pairs"][0]
    assert (pair["both"], pair["only_a"], pair["only_a_passed"], pair["only_b"], pair["only_b_passed"]) == (
        0, 4, 4, 4, 1)
    assert pair["success_diff"] == pytest.approx(-0.75)
    assert pair["sign_test_p"] == pytest.approx(ab.sign_test_p(4, 1))
