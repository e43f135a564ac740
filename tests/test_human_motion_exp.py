"""motion_scenes: the motion generator's guarantees (re-checked independently), the smoothness objective through the
body against finite differences, representation (z-rotation, unwrapped axis-angle), the cropped paper non-collision
against the all-points one, and a tiny train + sample + evaluate run with start-frame inpainting."""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax import train as train_lib
from sdjax.bodies import builtin_vertices, load_builtin_body, standing_pose
from sdjax.data import human_motion as hm
from sdjax.data.indoor_scenes import generate_scene
from sdjax.tasks.human import motion as M
from sdjax.tasks.human import non_collision_score, smoothness_loss
from sdjax.tasks.human import pose as P


@pytest.fixture(scope="module")
def body():
    return load_builtin_body()


def _stand_motions(rng, sc, n, T):
    """Hand-made standing motions (turning in place) on free floor spots of scene sc."""
    x0, x1, y0, y1 = sc.bounds
    out = np.repeat(np.repeat(standing_pose()[None, None], n, 0), T, 1)
    out[:, :, 0] = rng.uniform(x0 + 0.5, x1 - 0.5, n)[:, None]
    out[:, :, 1] = rng.uniform(y0 + 0.5, y1 - 0.5, n)[:, None]
    out[:, :, 5] = rng.uniform(-np.pi, np.pi, n)[:, None] + np.linspace(0, 0.5, T)[None]
    out[:, :, 6:] = rng.normal(0, 0.05, (n, 1, 21))
    return out.astype(np.float32)


def _room(seed, n, T, name):
    sc = generate_scene(seed, n_points=4096, max_splits=0, items_per_room=(2, 3))
    boxes = tuple(P.RoomBox(b.center, b.size, b.yaw, b.label) for b in sc.boxes)
    mot = _stand_motions(np.random.default_rng(seed), sc, n, T)
    return P.PoseRoom(name=name, points=sc.points, colors=sc.colors, boxes=boxes, floor_z=sc.floor_z,
                      bounds=sc.bounds, poses=mot, kind=np.asarray(["stand"] * n))


def test_generated_motions_pass_the_checks(body):
    """Every kept motion passes the generator's claims, re-checked here by brute force (exact box SDF, all points)."""
    sc = generate_scene(np.random.default_rng([2023, 0]), n_points=16384, max_splits=0, items_per_room=(2, 3))
    cfg = hm.MotionGenConfig(frames=16, candidates=2, steps=15, lr=0.015, n_walks=1, n_stands=2,
                             kinds=("walk", "stand"), sdf_dim=64, min_contact_frames=0.75)
    out = hm.generate_motions(body, sc, 0, cfg)
    assert out["tried"] > 0 and len(out["motions"]) > 0
    assert out["motions"].shape[1:] == (16, 27) and set(out["kind"]) <= set(hm.MOTION_KINDS)
    ci = np.nonzero(np.asarray(body.contact_mask))[0]
    verts = jax.jit(jax.vmap(lambda x: builtin_vertices(body, x)[0]))
    for x in out["motions"]:
        v = np.asarray(verts(jnp.asarray(x)))
        sd = hm.exact_scene_sdf(sc.boxes, sc.floor_z, v.reshape(-1, 3)).reshape(16, -1)
        assert (sd >= 0).mean(1).min() >= cfg.min_non_collision
        d = np.linalg.norm(v[:, ci, None, :] - sc.points[None, None], axis=-1).min((1, 2))
        assert (d < 0.02).mean() >= cfg.min_contact_frames
        assert np.abs(np.diff(x[:, 3:6], axis=0)).max() < 0.5  # root axis-angle continuous in time


def test_motion_smoothness_objective_gradient_matches_finite_differences(body):
    rng = np.random.default_rng(0)
    T = 5
    x = np.repeat(standing_pose()[None], T, 0) + rng.normal(0, 0.05, (T, 27))

    def a8(q):
        return smoothness_loss(jax.vmap(lambda f: builtin_vertices(body, f)[0])(q))

    vg = jax.jit(jax.value_and_grad(a8))  # one compiled program for the value and the gradient
    g = np.asarray(vg(jnp.asarray(x, jnp.float32))[1], np.float64)
    for _ in range(3):
        u = rng.normal(size=x.shape)
        u /= np.linalg.norm(u)
        eps = 1e-2
        fd = (float(vg(jnp.asarray(x + eps * u, jnp.float32))[0])
              - float(vg(jnp.asarray(x - eps * u, jnp.float32))[0])) / (2 * eps)
        assert np.sum(g * u) == pytest.approx(fd, rel=3e-2, abs=1e-6)
    # a rigid, constant-velocity translation has zero A8
    lin = np.repeat(standing_pose()[None], T, 0)
    lin[:, 0] = np.linspace(0, 0.4, T)
    assert float(vg(jnp.asarray(lin, jnp.float32))[0]) < 1e-9


def test_rotate_motions_keeps_bodies_and_continuity(body):
    rng = np.random.default_rng(1)
    T = 12
    m = np.repeat(standing_pose()[None, None], 2, 0).repeat(T, 1)
    m[:, :, 5] = np.linspace(2.8, 3.6, T)[None]  # a turn through pi
    m[:, :, 6:] = rng.normal(0, 0.2, (2, 1, 21))
    th = np.array([0.7, -2.0])
    r = M.rotate_motions_z(m, th)
    assert np.abs(np.diff(r[:, :, 3:6], axis=1)).max() < 0.2
    for b in range(2):
        c, s = np.cos(th[b]), np.sin(th[b])
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        for t in (0, T // 2, T - 1):
            v, _ = builtin_vertices(body, jnp.asarray(m[b, t], jnp.float32))
            vr, _ = builtin_vertices(body, jnp.asarray(r[b, t], jnp.float32))
            np.testing.assert_allclose(np.asarray(vr), np.asarray(v) @ Rz.T, atol=3e-5)
    lo, hi = M.fit_motion_bounds(m)
    assert np.all(np.abs(P.normalize(r, lo, hi)) <= 1.0)


def test_cropped_paper_non_collision_equals_all_points(body):
    sc = generate_scene(5, n_points=8192, max_splits=0, items_per_room=(3, 4))
    x = standing_pose()
    for dz in (0.0, -0.5):  # standing, and sunk into the floor
        x[2] = 1.282 + dz
        v, n = builtin_vertices(body, jnp.asarray(x, jnp.float32))
        full = float(non_collision_score(jnp.asarray(sc.points), v, n))
        crop = M.paper_non_collision(sc.points.astype(np.float64), np.asarray(v, np.float64), np.asarray(n))
        assert crop == pytest.approx(full, abs=1e-6)
    assert crop < 1.0


def test_tiny_train_sample_evaluate_with_start_frame(body, tmp_path):
    import experiments

    T = 6
    cfg = experiments.load_config("motion_scenes", "cpu", {
        # a PointNet encoder and T = 10 keep the compile short; the experiment itself uses the PointTransformer
        "diffusion.steps": 10, "model.horizon": T, "model.encoder": "pointnet", "model.num_tokens": 4,
        "model.n_points": 256, "model.d_model": 32, "model.num_heads": 1, "model.dim_head": 16,
        "train.batch_size": 4, "train.steps": 2, "train.log_every": 1, "data.sdf_dim": 24, "data.guide_points": 256,
        "data.observation": True})
    mod = experiments.get("motion_scenes")
    data = M.MotionTrainData([_room(3, 6, T, "room0000")], n_points=256, rotate=True, observation=True)
    b = data.batch(np.random.default_rng(0), 4)
    assert b["x"].shape == (4, T, 27) and b["obs_mask"][:, 0].all() and not b["obs_mask"][:, 1:].any()
    res = train_lib.train(cfg, data, out_dir=tmp_path, progress=False, save=False)
    assert np.isfinite(res.history[-1]["loss"])
    loaded = train_lib.LoadedModel(cfg=cfg, model=res.model, params=res.state.params, stats=res.state.stats,
                                   step=2, meta=data.metadata())
    room = _room(11, 3, T, "room0600")
    # K = 3 samples and 3 data motions in the test room: one compiled metrics program serves both
    args = argparse.Namespace(samples=3, cases_per_room=1, scale=2.5, seed=0, results=False)
    out = mod.evaluate(cfg, loaded, args, rooms=[room])
    for name in ("with_guidance", "without_guidance"):
        m = out[name]
        assert m["body"] == "builtin"
        for k in ("apd_transl", "apd_params", "apd_markers", "non_collision", "contact", "std_transl"):
            assert np.isfinite(m[k]), (name, k, m[k])
        assert 0.0 <= m["non_collision"] <= 1.0 and 0.0 <= m["contact"] <= 1.0
        # the observed start frame is reproduced (inpainting), up to the normalisation round trip
        mot = out["_motions"][0][name]
        starts = room.poses[:, 0]
        assert min(np.abs(mot[:, 0] - s).max() for s in starts) < 1e-4
    rec = mod.write_results(out, cfg, tmp_path / "motion.json", tmp_path / "human.md")
    assert {"command", "date", "machine", "with_guidance", "without_guidance"} <= set(rec)
    assert "Human motion in scenes" in (tmp_path / "human.md").read_text()
