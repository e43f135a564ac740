"""evals/grasp_robustness_labels.py: a label depends on its grasp alone (not on what else was labeled, nor on a
stopped and resumed run), and --save-tests writes the very copies that were tested, with their verdicts (fake,
deterministic physics on the perturbed pose)."""

import numpy as np
import pytest

import experiments
from sdjax.data import grasp_dataset as gd

DATASET = "assets/grasps_small/grasps.npz"


@pytest.fixture
def fake_physics(monkeypatch):
    """Physics whose verdict is a fixed function of the tested pose; records every batch it was given."""
    mod = experiments.get("grasp_multidex")
    calls = []

    def physics_test(hand, objs, q, names, protocol, backend, **kw):
        calls.append(np.asarray(q).copy())
        return np.sin(3000.0 * np.asarray(q)[:, 0] + 7.0 * np.asarray(q)[:, 12]) > 0, 0.01

    monkeypatch.setattr(mod, "physics_test", physics_test)
    return calls


def _run(tmp_path, name, *extra):
    import grasp_robustness_labels as rl

    out = tmp_path / f"{name}.npz"
    assert rl.main(["--dataset", DATASET, "--perturbations", "1", "--workers", "1", "--out", str(out),
                    "--results", str(tmp_path / f"{name}.json"), *extra]) == 0
    return out


def test_labels_do_not_depend_on_chunks_or_resuming(tmp_path, fake_physics):
    mod = experiments.get("grasp_multidex")
    ds = mod.load_grasps(experiments.load_config("grasp_multidex", None, {"data.dataset": DATASET}).data)
    whole = gd.match_robustness(ds, gd.load_robustness(_run(tmp_path, "whole", "--chunk", "1000")))
    validated = ds.success_scenediffuser.astype(bool)
    assert (whole[validated] >= 0).all() and (whole[~validated] == -1).all()
    assert 0 < whole[validated].mean() < 1  # the fake physics passes some copies and fails others
    # a stopped run (30 grasps), resumed in chunks of 7: the same label for every grasp
    part = _run(tmp_path, "resumed", "--chunk", "7", "--max-grasps", "30")
    assert (gd.match_robustness(ds, gd.load_robustness(part)) >= 0).sum() == 30
    _run(tmp_path, "resumed", "--chunk", "7")
    np.testing.assert_array_equal(gd.match_robustness(ds, gd.load_robustness(part)), whole)


def test_saved_tests_are_the_tested_copies_with_their_verdicts(tmp_path, fake_physics):
    out = _run(tmp_path, "labels", "--chunk", "1000", "--save-tests", str(tmp_path / "tests.npz"))
    tested = np.concatenate(fake_physics)
    z = np.load(tmp_path / "tests.npz")
    assert str(z["kind"]) == "evaluated_grasps"
    labels = gd.load_robustness(out)
    # the regenerated copies are the tested ones (as sets of rows: the labeling ran in a shuffled order)
    np.testing.assert_array_equal(np.sort(z["qpos"], axis=0), np.sort(tested, axis=0))
    assert len(z["qpos"]) == len(labels.key)
    np.testing.assert_array_equal(z["success"], np.sin(3000.0 * z["qpos"][:, 0] + 7.0 * z["qpos"][:, 12]) > 0)
    assert z["success"].mean() == pytest.approx(labels.robustness.mean())
    with pytest.raises(SystemExit, match="perturbations 1"):
        import grasp_robustness_labels as rl

        rl.main(["--dataset", DATASET, "--perturbations", "2", "--out", str(tmp_path / "two.npz"),
                 "--results", str(tmp_path / "two.json"), "--save-tests", str(tmp_path / "t2.npz")])
