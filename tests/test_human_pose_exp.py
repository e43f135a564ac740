"""pose_scenes: representation (normalisation, z-rotation), training batches, and a tiny train + evaluate run in
which guidance must lower the collision objective against no guidance for the same keys."""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import config as config_lib
from sdjax import train as train_lib
from sdjax.bodies import builtin_vertices, load_builtin_body, standing_pose
from sdjax.data.indoor_scenes import generate_scene
from sdjax.tasks.human import pose as P


@pytest.fixture(scope="module")
def body():
    return load_builtin_body()


def _room(seed: int, n_poses: int, name: str) -> P.PoseRoom:
    """A procedural room with standing poses on free floor spots (hand-made, no generator run)."""
    sc = generate_scene(seed, n_points=4096, max_splits=0, items_per_room=(2, 3))
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = sc.bounds
    poses = np.repeat(standing_pose()[None], n_poses, 0)
    poses[:, 0] = rng.uniform(x0 + 0.5, x1 - 0.5, n_poses)
    poses[:, 1] = rng.uniform(y0 + 0.5, y1 - 0.5, n_poses)
    poses[:, 5] = rng.uniform(-np.pi, np.pi, n_poses)
    poses[:, 6:] = rng.normal(0, 0.1, (n_poses, 21))
    boxes = tuple(P.RoomBox(b.center, b.size, b.yaw, b.label) for b in sc.boxes)
    return P.PoseRoom(name=name, points=sc.points, colors=sc.colors, boxes=boxes, floor_z=sc.floor_z,
                      bounds=sc.bounds, poses=poses.astype(np.float32), kind=np.asarray(["stand"] * n_poses))


def test_rotate_poses_z_rotates_the_posed_body(body):
    rng = np.random.default_rng(0)
    x = standing_pose()
    x[:3] = [1.0, -0.5, 0.9]
    x[3:6] = [0.3, -0.2, 2.5]
    x[6:] = rng.normal(0, 0.3, 21)
    th = 2.2
    xr = P.rotate_poses_z(x[None], np.array([th]))[0]
    v, _ = builtin_vertices(body, jnp.asarray(x, jnp.float32))
    vr, _ = builtin_vertices(body, jnp.asarray(xr, jnp.float32))
    c, s = np.cos(th), np.sin(th)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(np.asarray(vr), np.asarray(v) @ Rz.T, atol=2e-5)
    np.testing.assert_array_equal(xr[6:], x[6:])


def test_normalisation_bounds_and_roundtrip():
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 1, (50, 27))
    lo, hi = P.fit_bounds(poses, rotate=True)
    rot = P.rotate_poses_z(poses, rng.uniform(-np.pi, np.pi, 50))
    # the dataset's poses, rotated or not, fall inside the bounds (within the 5 % margin)
    for p in (poses, rot):
        z = P.normalize(p, lo, hi)
        assert np.all(np.abs(z[:, 6:]) < 1.0) and np.all(np.abs(z[:, [0, 1, 2]]) < 1.0)
    np.testing.assert_allclose(P.denormalize(P.normalize(poses, lo, hi), lo, hi), poses, atol=1e-5)
    with pytest.raises(ValueError, match="poses"):
        P.fit_bounds(np.zeros((3, 26)))


def test_physical_guide_step_is_metres_through_the_normalisation():
    # the "physical" preconditioner maps the normalised gradient to the gradient in pose units and the clipped step
    # back: a translation step is lambda x clip(dloss/dx) metres, whatever the normalisation range
    from sdjax import diffusion

    lo, hi = np.full(27, -1.0), np.full(27, 1.0)
    lo[:3], hi[:3] = [-4.0, -4.0, 0.5], [4.0, 4.0, 1.3]
    assert P.guide_precondition(lo, hi, "normalised") is None
    pc = P.guide_precondition(lo, hi, "physical")
    np.testing.assert_allclose(pc[0, :3], [0.25, 0.25, 2.5])
    with pytest.raises(ValueError, match="guide units"):
        P.guide_precondition(lo, hi, "metres")
    assert P.guide_box(27, False) is None
    blo, bhi = P.guide_box(27, True)  # root (transl, orientation) free, joints inside the normalised range
    assert blo.shape == (1, 27) and np.all(np.isinf(blo[0, :6])) and np.all(blo[0, 6:] == -1) and np.all(bhi == -blo)
    target = np.array([3.0, -3.0, 0.9])  # a loss pulling the translation towards a far point, |grad| = 1 per axis

    def phi(z, _c):
        x = P.denormalize(z[0], jnp.asarray(lo), jnp.asarray(hi))
        return -jnp.sum(jnp.abs(x[:3] - jnp.asarray(target)))

    mu = jnp.asarray(P.normalize(np.zeros(27) + np.r_[0.0, 0.0, 0.5, np.zeros(24)], lo, hi))[None, None]
    for units, want in (("physical", 2.5 * 0.1), ("normalised", None)):
        g = diffusion.Guide(phi, scale=2.5, precondition=P.guide_precondition(lo, hi, units))
        out = diffusion.apply_guides((g,), mu, None, 0, 1.0)
        dx = P.denormalize(np.asarray(out[0, 0]), lo, hi)[:3] - P.denormalize(np.asarray(mu[0, 0]), lo, hi)[:3]
        if want is not None:
            np.testing.assert_allclose(np.abs(dx), want, rtol=1e-4)  # 0.25 m on every axis
        else:  # the paper's step: 0.25 normalised units = 1 m in x, y and 0.1 m in z
            np.testing.assert_allclose(np.abs(dx), [1.0, 1.0, 0.1], rtol=1e-4)


def test_train_batch_shapes_and_rotation_consistency():
    rooms = [_room(3, 6, "room0000")]
    data = P.PoseTrainData(rooms, n_points=512, rotate=True)
    b = data.batch(np.random.default_rng(0), 4)
    assert b["x"].shape == (4, 1, 27) and b["points"].shape == (4, 512, 6)
    assert np.all(np.abs(b["x"]) <= 1.0)
    # the floor stays at z = 0 under z-rotation, and the rotated points lie within the room's radius
    r = np.max(np.linalg.norm(rooms[0].points[:, :2], axis=1))
    assert np.all(np.linalg.norm(b["points"][..., :2], axis=-1) <= r + 1e-4)
    assert set(data.metadata()) >= {"xmin", "xmax", "n_items"}


def test_tiny_train_and_evaluate_guidance_lowers_collision(body, tmp_path):
    import experiments

    cfg = experiments.load_config("pose_scenes", "cpu", {
        # a PointNet encoder and T = 20 keep the compile short; the experiment itself uses the PointTransformer
        "diffusion.steps": 20, "model.encoder": "pointnet", "model.num_tokens": 4, "model.n_points": 256,
        "model.d_model": 32, "model.num_heads": 1, "model.dim_head": 16, "model.encoder_width": 0.25,
        "train.batch_size": 4, "train.steps": 3, "train.log_every": 1, "data.sdf_dim": 32, "data.guide_points": 512})
    mod = experiments.get("pose_scenes")
    data = P.PoseTrainData([_room(3, 8, "room0000")], n_points=cfg.model.n_points, rotate=True)
    res = train_lib.train(cfg, data, out_dir=tmp_path, progress=False, save=False)
    assert len(res.history) == 3 and np.isfinite(res.history[-1]["loss"])
    loaded = train_lib.LoadedModel(cfg=cfg, model=res.model, params=res.state.params, stats=res.state.stats,
                                   step=3, meta=data.metadata())
    args = argparse.Namespace(samples=8, sample_batch=8, scale=2.5, seed=0, results=False)
    out = mod.evaluate(cfg, loaded, args, rooms=[_room(11, 4, "room0600")])
    for name in ("with_guidance", "without_guidance"):
        m = out[name]
        assert m["body"] == "builtin"
        for k in ("apd_transl", "apd_params", "apd_markers", "non_collision", "contact", "std_transl"):
            assert np.isfinite(m[k]), (name, k, m[k])
        assert 0.0 <= m["non_collision"] <= 1.0 and 0.0 <= m["contact"] <= 1.0
    # same keys: guidance (alpha 1.0 A6 + 0.02 A7, lambda 2.5, clip before scale) must reduce the A6 objective
    assert out["with_guidance"]["objective_collision"] < out["without_guidance"]["objective_collision"]
    rec = mod.write_results(out, cfg, tmp_path / "pose.json", tmp_path / "human.md")
    assert {"command", "date", "machine", "with_guidance", "without_guidance"} <= set(rec)
    assert "not like-for-like" in (tmp_path / "human.md").read_text()


def test_room_cache_roundtrip_and_sdf(tmp_path):
    from sdjax.data.scene_sdf import _box_sdf, scene_sdf_query

    sc = generate_scene(5, n_points=2048, max_splits=0, items_per_room=(2, 3))
    poses = {"poses": np.random.default_rng(0).normal(size=(3, 27)).astype(np.float32), "kind": ["sit", "lie", "stand"]}
    P._save_room(tmp_path / "room0000.npz", sc, poses)
    r = P._load_room(tmp_path / "room0000.npz")
    np.testing.assert_array_equal(r.points, sc.points)
    np.testing.assert_array_equal(r.poses, poses["poses"])
    assert list(r.kind) == poses["kind"] and len(r.boxes) == len(sc.boxes) and r.bounds == pytest.approx(sc.bounds)
    sdf = P.room_sdf(r, dim=48)
    lo, hi = [sc.bounds[0], sc.bounds[2], 0.05], [sc.bounds[1], sc.bounds[3], 2.0]
    q = np.random.default_rng(1).uniform(lo, hi, (200, 3))
    exact = np.minimum(q[:, 2] - sc.floor_z, np.min([_box_sdf(q, b.center, b.size, b.yaw) for b in sc.boxes], 0))
    got = np.asarray(scene_sdf_query(sdf, jnp.asarray(q, jnp.float32)))
    assert np.median(np.abs(got - exact)) < 0.02  # trilinear on a ~20 cm grid: exact away from edges
    with pytest.raises(FileNotFoundError, match="meta.json"):
        P.load_pose_split(tmp_path, "train")


def test_pose_metrics_hand_made(body):
    sc = generate_scene(5, n_points=65536, max_splits=0, items_per_room=(0, 0))  # an empty room: floor + walls
    room = P.PoseRoom("r", sc.points, sc.colors, tuple(P.RoomBox(b.center, b.size, b.yaw, b.label) for b in sc.boxes),
                      sc.floor_z, sc.bounds, np.zeros((0, 27), np.float32), np.zeros(0, str))
    sdf = P.room_sdf(room, dim=48)
    stand = np.repeat(standing_pose(1.282 + 0.005)[None], 3, 0).astype(np.float32)
    stand[1, 5], stand[2, 0] = 1.0, 0.4  # another yaw, another place
    sunk = stand.copy()
    sunk[:, 2] -= 0.6  # legs below the floor
    ms, mk = P.pose_metrics(body, stand, sdf, sc.points), P.pose_metrics(body, sunk, sdf, sc.points)
    assert ms["contact"] == 1.0 and ms["non_collision_sdf"] > 0.97 and ms["objective_collision"] < 0.01
    assert mk["non_collision_sdf"] < 0.8 and mk["non_collision"] < ms["non_collision"]
    assert mk["objective_collision"] > 0.1
    # closed forms: transl pair distances 0, 0.4, 0.4 -> APD 0.8 / 3; markers ignore translation
    assert ms["apd_transl"] == pytest.approx(0.8 / 3, rel=1e-5)
    assert mk["apd_markers"] == pytest.approx(ms["apd_markers"], rel=1e-4) and ms["apd_markers"] > 0
    # contact_gap: the soles 5 mm above the floor points touch; lifted 0.3 m, the gap is about 0.3 m (the floor
    # points are ~1 cm apart) and contact is lost
    lifted = stand.copy()
    lifted[:, 2] += 0.3
    ml = P.pose_metrics(body, lifted, sdf, sc.points)
    assert ms["contact_gap"] < 0.02 and ml["contact"] == 0.0 and 0.29 < ml["contact_gap"] < 0.32
