"""Grasp quality features (``sdjax.synth._quality``), the learned scorer (``sdjax.synth._scorer``) and reranking
(``experiments.grasp_multidex.rerank_sampled``): distances against a flat cube face, the net push of one-sided
contacts, ROC AUC against the pairwise definition, a scorer that learns a separable rule and survives a save/load,
and reranking that keeps each object's best rows."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import grasp_multidex as gm
from sdjax.synth import (
    GraspScorer,
    feature_names,
    grasp_features,
    load_scorer,
    roc_auc,
    train_scorer,
)
from test_synth_refine import _facing as _palm_facing  # the palm centre gap m off the cube's +x face, facing it
from test_synth_refine import setup  # noqa: F401  (the module fixture: hand, synth hand, 6 cm cube)


def test_feature_vector_names_and_distances_against_the_flat_face(setup):
    hand, sh, so = setup
    names = feature_names(sh)
    far = np.asarray(grasp_features(sh, so, _palm_facing(sh, 0.2)))
    assert far.shape == (len(names),) and np.all(np.isfinite(far))
    f = dict(zip(names, far))
    # 20 cm away: every link clips at 30 mm, nothing is near, nothing is inside, no push
    assert all(f[f"d_{n}"] == pytest.approx(3.0) for n in hand.link_names)
    assert f["near_links"] == 0 and f["thumb_near"] == 0 and f["depth_max"] == 0 and f["fc_force"] < 1e-5
    # the face is flat: moving the hand 7 mm along x moves the palm's distance 7 mm (0.7 in units of 10 mm)
    d = [dict(zip(names, np.asarray(grasp_features(sh, so, _palm_facing(sh, g)))))["d_palm"] for g in (0.02, 0.027)]
    assert d[1] - d[0] == pytest.approx(0.7, abs=0.01) and 0 < d[0] < 2.0


def test_one_sided_contact_pushes_one_way_and_sinking_shows_depth(setup):
    """A palm pressed 3 mm into one face: the near points push one way (no opposing contact), so the net push per
    point is far from 0; the depth is the sink, up to the surface sampling."""
    _, sh, so = setup
    names = feature_names(sh)
    f = dict(zip(names, np.asarray(grasp_features(sh, so, _palm_facing(sh, 0.0)))))
    ref = f["d_palm"]
    f = dict(zip(names, np.asarray(grasp_features(sh, so, _palm_facing(sh, -0.003 - 0.01 * ref)))))
    assert f["near_links"] >= 0.1  # the palm (and perhaps finger bases) within 5 mm
    # the palm is wider than the 6 cm face, so the near points past its edges push diagonally; the pushes still do
    # not cancel (0 would be a balanced grip)
    assert 0.5 < f["fc_force"] <= 1.0
    assert f["depth_max"] == pytest.approx(0.3, abs=0.05) and f["inside_2mm"] > 0


def test_features_are_differentiable(setup):
    _, sh, so = setup
    q = _palm_facing(sh, 0.004)
    g = jax.grad(lambda x: grasp_features(sh, so, x)[feature_names(sh).index("d_palm")])(q)
    assert np.all(np.isfinite(np.asarray(g)))
    assert float(g[0]) == pytest.approx(100.0, rel=0.05)  # d_palm (per 10 mm) grows 1:1 with x off the +x face


def test_roc_auc_matches_the_pairwise_definition():
    rng = np.random.default_rng(0)
    s = np.round(rng.normal(size=200), 1)  # ties
    y = rng.random(200) < 1 / (1 + np.exp(-2 * s))
    pos, neg = s[y], s[~y]
    pairwise = np.mean((pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :]))
    assert roc_auc(s, y) == pytest.approx(pairwise, abs=1e-12)
    assert roc_auc(np.arange(4), np.array([0, 0, 1, 1], bool)) == 1.0
    assert roc_auc(-np.arange(4), np.array([0, 0, 1, 1], bool)) == 0.0
    assert np.isnan(roc_auc(np.arange(3), np.ones(3, bool)))


def test_scorer_learns_a_separable_rule_and_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(2000, 5)) * np.array([1, 1, 1, 10, 0.1])
    y = x[:, 0] - x[:, 1] + 0.1 * x[:, 3] > 0.5  # unbalanced, scaled columns
    sc = train_scorer(x[:1500], y[:1500], steps=800, feature_names=tuple("abcde"))
    assert roc_auc(np.asarray(sc.logit(x[1500:])), y[1500:]) > 0.97
    back = load_scorer(sc.save(tmp_path / "s.npz"))
    np.testing.assert_allclose(np.asarray(back.logit(x)), np.asarray(sc.logit(x)), rtol=1e-6, atol=1e-6)
    assert back.feature_names == tuple("abcde")
    with pytest.raises(ValueError, match="not a grasp scorer"):
        np.savez(tmp_path / "other.npz", a=1)
        load_scorer(tmp_path / "other.npz")


def test_rerank_keeps_each_objects_best_rows(monkeypatch):
    """A linear scorer over a fake one-column feature (qpos[:, 0]) keeps, per object, the rows with the largest
    value, in their drawn order, and every per-row array follows."""
    import sdjax.synth as synth

    monkeypatch.setattr(gm, "_synth_hand", lambda name: None)
    monkeypatch.setattr(gm, "_synth_objects", lambda names: None)
    monkeypatch.setattr(synth, "batch_features", lambda sh, objs, idx, q, squeeze=False: jnp.asarray(q)[:, :1])
    monkeypatch.setattr(synth, "feature_names", lambda sh, squeeze=False: ("x",))
    sc = GraspScorer(mean=jnp.zeros(1), std=jnp.ones(1), weights=(jnp.ones((1, 1)),), biases=(jnp.zeros(1),),
                     feature_names=("x",))
    q = np.zeros((8, 33))
    q[:, 0] = [3, 1, 4, 1, 5, 9, 2, 6]
    names = np.array(["a"] * 4 + ["b"] * 4)
    g = {"qpos": q, "object_name": names, "object_rot_mat": np.arange(8)[:, None] * np.ones((8, 9))}
    import experiments

    cfg = experiments.load_config("grasp_multidex", "demo", {})
    timing = {}
    out = gm.rerank_sampled(cfg, g, ["a", "b"], sc, 2, timing)
    assert out["qpos"][:, 0].tolist() == [3, 4, 9, 6]  # a: 3, 4 (rows 0, 2); b: 9, 6 (rows 5, 7)
    assert out["object_rot_mat"][:, 0].tolist() == [0, 2, 5, 7] and out["object_name"].tolist() == list("aabb")
    np.testing.assert_allclose(out["rerank_logit"], [3, 4, 9, 6])
    assert timing["rerank_s"] >= 0
    bad = sc.replace(feature_names=("y",))
    with pytest.raises(ValueError, match="other features"):
        gm.rerank_sampled(cfg, g, ["a", "b"], bad, 2)
    # a depth cap of 10 mm (the results' nearest-point depth): a's 4 (25 mm) goes behind its shallow rows; of b only
    # the 5 is within the cap, so b is filled with its least deep other row (the 2 at 12 mm, not the 9 or the 6)
    depth_m = np.array([0.0, 0.0, 25.0, 3.0, 8.0, 40.0, 12.0, 30.0]) / 1000.0
    monkeypatch.setattr(gm, "grasp_penetration", lambda kin, qpos, object_name, names: depth_m)
    out = gm.rerank_sampled(cfg, g, ["a", "b"], sc, 2, max_depth_mm=10.0)
    assert out["qpos"][:, 0].tolist() == [3, 1, 5, 2]  # a: rows 0, 1 (the tied 1s keep their drawn order); b: 4, 6
    np.testing.assert_allclose(out["rerank_depth_mm"], [0.0, 0.0, 8.0, 12.0])


def test_scorer_eval_folds_hold_out_whole_objects_and_top_fraction_is_per_object():
    import grasp_scorer as gs  # evals/ (on the path through tests/conftest.py)

    names = np.repeat(np.array(list("abcdefg")), 5)
    folds = gs.folds_by_object(names, 3, seed=0)
    assert np.all(np.sum(folds, axis=0) == 1)  # every row tested exactly once
    for m in folds:
        assert not set(names[m]) & set(names[~m])  # an object is all in or all out
    # top 1/2 = the best 3 of 5 rows per object: a: 5, 4, 3 -> 2 pass; b: 9, then ties kept in drawn order (rows 6,
    # 7) -> 2 pass; so (2/3 + 2/3) / 2
    score = np.array([5, 4, 3, 2, 1, 9, 1, 1, 1, 1], float)
    ok = np.array([1, 1, 0, 0, 0, 0, 1, 1, 0, 0], bool)
    nm = np.repeat(np.array(["a", "b"]), 5)
    assert gs.top_fraction_pass_rate(score, ok, nm, 2) == pytest.approx(2 / 3)
    assert gs.top_fraction_pass_rate(score, ok, nm, 5) == pytest.approx(0.5)  # a: 1 of 1, b: 0 of 1


def test_score_objective_is_the_rerank_logit_in_the_training_frame(setup):
    """Success guidance (``ScoreObjective``) scores a normalised training-frame sample (object rotated by R, hand
    rotation identity) exactly as reranking scores its back-transformed object-frame grasp, and its gradient
    matches finite differences."""
    from sdjax.geometry.rotations import rot6d_to_matrix
    from sdjax.synth import ScoreObjective, stack_objects
    from sdjax.tasks import grasp as task

    _, sh, so = setup
    names = feature_names(sh)
    rng = np.random.default_rng(0)
    w = rng.normal(size=(len(names), 8)).astype(np.float32) * 0.3
    sc = GraspScorer(mean=jnp.zeros(len(names)), std=jnp.ones(len(names)),
                     weights=(jnp.asarray(w), jnp.asarray(rng.normal(size=(8, 1)).astype(np.float32))),
                     biases=(jnp.zeros(8), jnp.zeros(1)), feature_names=names)
    norm = task.multidex_normalizer()
    q0 = _palm_facing(sh, 0.003)  # object frame: hand rotation R_h, translation t_h
    R_h = rot6d_to_matrix(q0[3:9])
    R = R_h.T  # the object rotation of the training frame, where the hand rotation is identity
    x27 = jnp.concatenate([R @ q0[:3], q0[9:]])
    x = norm.normalize(x27)[None]
    obj = ScoreObjective(sh, stack_objects([so]), sc, norm)
    cond = {"obj_index": jnp.asarray(0), "obj_rot": R}
    np.testing.assert_allclose(np.asarray(obj.qpos(x, cond)), np.asarray(q0), atol=1e-5)
    want = float(sc.logit(grasp_features(sh, so, q0)))
    assert float(obj(x, cond)) == pytest.approx(want, abs=1e-4)
    g = np.asarray(jax.grad(obj)(x, cond))
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 0
    h = 1e-3
    for j in (0, 1, 2, 10):  # the translation (continuous in the distances) and one joint
        e = np.zeros((1, 27), np.float32)
        e[0, j] = h
        fd = (float(obj(x + e, cond)) - float(obj(x - e, cond))) / (2 * h)
        assert fd == pytest.approx(float(g[0, j]), rel=0.1, abs=0.05)


def test_squeeze_target_features_on_a_far_and_a_one_sided_hand(setup):
    """The squeeze-target features: a hand 20 cm away touches nothing, so the squeeze moves nothing and nothing
    presses; a palm hovering 3 mm off one face gets its touching fingers driven into that face, so the hand presses
    at the target; the pushes' balance lies in (0, 1]."""
    from sdjax.synth import SQUEEZE_FEATURES, uses_squeeze

    _, sh, so = setup
    names = feature_names(sh, squeeze=True)
    assert names[-len(SQUEEZE_FEATURES):] == SQUEEZE_FEATURES and uses_squeeze(names)
    assert not uses_squeeze(feature_names(sh))
    far = dict(zip(names, np.asarray(grasp_features(sh, so, _palm_facing(sh, 0.2), squeeze=True))))
    assert far["sq_press"] == 0 and far["sq_links"] == 0 and far["sq_balance"] == 0 and far["sq_depth"] == 0
    base = np.asarray(grasp_features(sh, so, _palm_facing(sh, 0.003)))
    near = np.asarray(grasp_features(sh, so, _palm_facing(sh, 0.003), squeeze=True))
    np.testing.assert_allclose(near[:len(base)], base, atol=1e-6)  # the other features are unchanged
    f = dict(zip(names, near))
    assert f["sq_press"] > 0 and f["sq_links"] >= 0.1 and f["sq_depth"] > 0.1  # sinks more than 1 mm somewhere
    # the palm is wider than the 6 cm face, so the driven fingers also wrap its edges: the pushes partly cancel
    assert 0.2 < f["sq_balance"] <= 1.0 + 1e-6 and np.isfinite(f["sq_torque"])
    g = jax.grad(lambda x: grasp_features(sh, so, x, squeeze=True)[-6])(_palm_facing(sh, 0.003))
    assert np.all(np.isfinite(np.asarray(g)))
