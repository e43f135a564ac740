"""grasp_multidex: the UR-frame back-transform, and a tiny end-to-end train + sample on CPU."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import experiments
from sdjax.data import grasp_dataset as gd
from sdjax.geometry.rotations import random_rotation, rot6d_to_matrix
from sdjax.robots import build_kinematics, hand_points, load_hand, qpos33_to_pose
from sdjax.tasks import grasp as task

OBJECTS = ("contactdb+cube_small", "contactdb+cube_medium")


def _grasps(n, seed):
    """Object-frame grasps with a learnable structure: [t, q] in the UR frame lie on a 1-D curve."""
    hand = load_hand("shadowhand")
    rng = np.random.default_rng(seed)
    R = np.asarray(jax.vmap(random_rotation)(jax.random.split(jax.random.PRNGKey(seed), n)), np.float64)
    u = rng.uniform(0.2, 0.8, size=(n, 1))
    q = hand.lower + (hand.upper - hand.lower) * u
    t_ur = np.array([0.0, 0.05, -0.3]) + 0.04 * (u - 0.5) * np.array([1.0, 0.5, 0.2])
    t = np.einsum("gij,gj->gi", R, t_ur)  # hand at (R, R t_ur) in the object frame
    return np.concatenate([t, R[:, :, 0], R[:, :, 1], q], -1)


def test_back_transform_inverts_the_ur_view_and_preserves_contacts():
    hand = load_hand("shadowhand")
    kin = build_kinematics(hand, dtype=jnp.float64) if jax.config.jax_enable_x64 else build_kinematics(hand)
    qpos = _grasps(4, 0)
    ds = gd.make_grasp_dataset(qpos, np.array([OBJECTS[0]] * 4))
    view = gd.ur_training_view(ds)
    for i in range(4):
        back = np.asarray(task.back_transform(jnp.asarray(view["x"][i], jnp.float32),
                                              jnp.asarray(view["object_rot_mat"][i], jnp.float32)))
        np.testing.assert_allclose(back, qpos[i], atol=2e-5)
        # hand points in the UR frame, rotated back by R_o^T, equal the object-frame hand points
        t, R, q = qpos33_to_pose(jnp.asarray(qpos[i], jnp.float32))
        p_obj, _ = hand_points(kin, t, R, q)
        p_ur, _ = hand_points(kin, jnp.asarray(view["x"][i, :3], jnp.float32), jnp.eye(3), q)
        Ro = np.asarray(view["object_rot_mat"][i])
        np.testing.assert_allclose(np.asarray(p_ur) @ Ro, np.asarray(p_obj), atol=2e-5)  # rows: R_o^T p
    # the original's (R, R t) is not the inverse for a non-trivial rotation
    bad = np.asarray(task.back_transform(jnp.asarray(view["x"][0], jnp.float32),
                                         jnp.asarray(view["object_rot_mat"][0], jnp.float32),
                                         original_back_transform=True))
    assert np.abs(bad - qpos[0]).max() > 1e-2


def test_tiny_train_loss_falls_and_samples_stay_in_joint_limits(tmp_path):
    qpos = np.concatenate([_grasps(48, 1), _grasps(48, 2)])
    names = np.array([OBJECTS[0]] * 48 + [OBJECTS[1]] * 48)
    path = gd.save_grasp_dataset(tmp_path / "grasps.npz", gd.make_grasp_dataset(
        qpos, names, success_scenediffuser=np.ones(96, bool)))
    cfg = experiments.load_config("grasp_multidex", "demo", {
        "data.dataset": str(path), "data.objects": ",".join(OBJECTS), "data.num_points": 128, "model.n_points": 128,
        "train.steps": 240, "train.batch_size": 16, "train.log_every": 1, "train.lr": 1e-3, "model.d_model": 256,
        "model.nblocks": 1, "model.num_heads": 4, "model.dim_head": 64, "diffusion.steps": 50,
        "diffusion.beta_end": 0.2,
        "train.out_dir": str(tmp_path / "run")})
    mod = experiments.get("grasp_multidex")
    from sdjax import train as T

    data = mod.train_data(cfg)
    assert data.x.shape == (96, 27) and np.abs(data.x).max() <= 1.0 + 1e-6
    res = T.train(cfg, data, progress=False)
    losses = [h["loss"] for h in res.history]
    assert np.mean(losses[-40:]) < 0.7 * np.mean(losses[:5]), (losses[:5], losses[-40:])
    loaded = T.load_checkpoint(tmp_path / "run")
    assert loaded.meta["normalizer"]["lower"] and len(loaded.meta["joint_std"]) == 24
    g = mod.sample_grasps(cfg, loaded, list(OBJECTS), 8, guidance_scale=0.0, seed=0)
    # several guidance scales in one vmapped program: each equals its own sample_grasps call (same rotations and
    # noise; that a per-sample lambda equals the guide's scale is tested in test_grasp_sweep.py)
    one = [mod.sample_grasps(cfg, loaded, list(OBJECTS), 4, guidance_scale=lam, seed=1) for lam in (0.05, 5.0)]
    many = mod.sample_grasps_sweep(cfg, loaded, list(OBJECTS), 4, [0.05, 5.0], seed=1)
    for a, b in zip(one, many):
        np.testing.assert_allclose(b["qpos"], a["qpos"], atol=2e-4)
        np.testing.assert_array_equal(b["object_name"], a["object_name"])
        np.testing.assert_allclose(b["object_rot_mat"], a["object_rot_mat"], atol=1e-6)
    assert g["qpos"].shape == (16, 33) and np.all(np.isfinite(g["qpos"]))
    hand = load_hand("shadowhand")
    q = g["qpos"][:, 9:]
    inside = np.all((q >= hand.lower - 1e-4) & (q <= hand.upper + 1e-4), axis=1)
    assert inside.mean() >= 0.9, inside.mean()
    # the samples learned the data's structure: all 24 joints sit at one common fraction u of their range
    # (independent uniform joints would give a spread of about 0.29)
    r = (q - hand.lower) / (hand.upper - hand.lower)
    assert np.median(r.std(axis=1)) < 0.15, np.median(r.std(axis=1))
    # the sampled hand rotation is the inverse of the test rotation (back-transform)
    Rh = np.asarray(jax.vmap(rot6d_to_matrix)(jnp.asarray(g["qpos"][:, 3:9])))
    np.testing.assert_allclose(Rh, np.swapaxes(g["object_rot_mat"], 1, 2), atol=1e-4)
    # deterministic DDIM (eta 0, 10 steps) through the same entry points: inside the limits, and the sweep runs it
    d = mod.sample_grasps(cfg, loaded, list(OBJECTS), 8, guidance_scale=0.0, seed=0, method="ddim", ddim_steps=10)
    qd = d["qpos"][:, 9:]
    assert np.all((qd >= hand.lower - 1e-4) & (qd <= hand.upper + 1e-4), axis=1).mean() >= 0.9
    assert not np.allclose(d["qpos"], g["qpos"], atol=1e-3)  # another reverse process than DDPM's
    dd = mod.sample_grasps_sweep(cfg, loaded, list(OBJECTS), 4, [0.05], seed=1, method="ddim", ddim_steps=10)[0]
    one_d = mod.sample_grasps(cfg, loaded, list(OBJECTS), 4, guidance_scale=0.05, seed=1, method="ddim",
                              ddim_steps=10)
    np.testing.assert_allclose(dd["qpos"], one_d["qpos"], atol=2e-4)


@pytest.mark.parametrize("rule", ["sdf", "nearest_point"])
def test_max_penetration_trains_on_the_shallow_grasps_only(rule):
    """``data.max_penetration_mm`` drops the validated grasps whose hand sits deeper in the object than the limit
    (by ``data.penetration_rule``); the rest are the same rows as without it (the normaliser is refitted on what is
    kept)."""
    mod = experiments.get("grasp_multidex")
    base = {"data.dataset": "assets/grasps_small/grasps.npz", "data.num_points": 128, "model.n_points": 128,
            "data.penetration_rule": rule}
    cfg0 = experiments.load_config("grasp_multidex", "demo", base)
    d0 = mod.train_data(cfg0)
    ds = mod.load_grasps(cfg0.data)
    rows = ds.success_scenediffuser & np.isin(ds.object_name, list(d0.object_names))
    pen = mod.training_penetration_mm(cfg0.data, ds, rows)
    assert np.isinf(pen[~rows]).all() and np.isfinite(pen[rows]).all()
    thr = float(np.median(pen[rows]))
    cfg1 = experiments.load_config("grasp_multidex", "demo", {**base, "data.max_penetration_mm": thr})
    d1 = mod.train_data(cfg1)
    shallow = pen[rows] <= thr
    assert 0 < len(d1.x) == shallow.sum() < len(d0.x)
    x0 = np.asarray(d0.normalizer.denormalize(jnp.asarray(d0.x)))[shallow]
    np.testing.assert_allclose(np.asarray(d1.normalizer.denormalize(jnp.asarray(d1.x))), x0, atol=1e-4)
    assert mod.training_summary(cfg1)["max_penetration_mm"] == thr
    assert mod.training_summary(cfg1)["penetration_rule"] == rule
    other = mod.training_penetration_mm(cfg0.data, ds, rows, rule="nearest_point" if rule == "sdf" else "sdf")
    assert not np.allclose(other[rows], pen[rows])  # the two rules are different depths
    if rule == "nearest_point":  # every shipped grasp touches the object by this rule, so a tiny limit keeps none
        with pytest.raises(ValueError, match="max_penetration_mm"):
            mod.train_data(experiments.load_config("grasp_multidex", "demo", {**base, "data.max_penetration_mm": 1e-9}))
    with pytest.raises(ValueError, match="penetration_rule"):
        mod.training_penetration_mm(cfg0.data, ds, rows, rule="mesh")


def test_a_checkpoint_saved_before_a_field_existed_loads_with_its_old_behaviour():
    from sdjax.train import with_legacy_defaults

    mod = experiments.get("grasp_multidex")
    old = {"data": {"max_penetration_mm": 10.0}, "train": {"steps": 5}}
    got = with_legacy_defaults(old, mod.LEGACY_DEFAULTS)
    assert got["data"]["penetration_rule"] == "nearest_point" and "penetration_rule" not in old["data"]
    assert with_legacy_defaults({"data": {"penetration_rule": "sdf"}}, mod.LEGACY_DEFAULTS)["data"] == {
        "penetration_rule": "sdf"}
    assert mod.CONFIG.data.penetration_rule == "sdf"


def test_min_robustness_trains_on_the_labeled_robust_grasps_only(tmp_path):
    """``data.min_robustness`` keeps the validated grasps whose label (``robustness.npz``, matched by object and
    exact qpos) reaches it; unlabeled grasps are dropped; a missing label file says how to make one."""
    mod = experiments.get("grasp_multidex")
    base = {"data.dataset": "assets/grasps_small/grasps.npz", "data.num_points": 128, "model.n_points": 128}
    cfg0 = experiments.load_config("grasp_multidex", "demo", base)
    d0 = mod.train_data(cfg0)
    ds = mod.load_grasps(cfg0.data)
    rows = np.flatnonzero(ds.success_scenediffuser & np.isin(ds.object_name, list(d0.object_names)))
    assert len(rows) == len(d0.x)
    labeled = rows[: 2 * len(rows) // 3]  # the last third has no label
    r = np.where(np.arange(len(labeled)) % 2 == 0, 1.0, 0.5)
    path = tmp_path / "rob.npz"
    gd.save_robustness(path, gd.RobustnessLabels.of(ds, labeled, r, {"perturbations": 2}))
    back = gd.load_robustness(path)
    assert back.settings == {"perturbations": 2}
    m = gd.match_robustness(ds, back)
    np.testing.assert_array_equal(m[labeled], r)
    assert (np.delete(m, labeled) == -1).all()
    nudged = gd.make_grasp_dataset(ds.qpos + np.eye(33)[0] * 1e-12, ds.object_name, ds.object_rot_mat)
    assert (gd.match_robustness(nudged, back) == -1).all()  # a key is the exact pose: any change is another grasp
    cfg1 = experiments.load_config("grasp_multidex", "demo", {**base, "data.min_robustness": 1.0,
                                                              "data.robustness": str(path)})
    d1 = mod.train_data(cfg1)
    keep = np.isin(rows, labeled[r >= 1.0])
    assert len(d1.x) == keep.sum() == (r >= 1.0).sum()
    x0 = np.asarray(d0.normalizer.denormalize(jnp.asarray(d0.x)))[keep]
    np.testing.assert_allclose(np.asarray(d1.normalizer.denormalize(jnp.asarray(d1.x))), x0, atol=1e-4)
    assert mod.training_summary(cfg1)["min_robustness"] == 1.0
    # the exported training set trains on the same grasps and clouds with no filter and no label file
    exp = mod.export_training_set(cfg1, tmp_path / "subset")
    d2 = mod.train_data(experiments.load_config("grasp_multidex", "demo", {**base, "data.dataset": str(exp)}))
    assert d2.object_names == d1.object_names
    np.testing.assert_allclose(np.asarray(d2.normalizer.denormalize(jnp.asarray(d2.x))),
                               np.asarray(d1.normalizer.denormalize(jnp.asarray(d1.x))), atol=1e-4)
    np.testing.assert_array_equal(d2.clouds, d1.clouds)
    cfg2 = experiments.load_config("grasp_multidex", "demo", {**base, "data.min_robustness": 0.5,
                                                              "data.robustness": str(path)})
    assert len(mod.train_data(cfg2).x) == len(labeled)
    with pytest.raises(FileNotFoundError, match="grasp_robustness_labels"):
        mod.train_data(experiments.load_config("grasp_multidex", "demo", {
            **base, "data.min_robustness": 0.5, "data.robustness": str(tmp_path / "none.npz")}))
