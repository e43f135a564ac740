"""The SMPL-X / PROX route of pose_scenes and motion_scenes on a tiny PROX-format fixture (two box scenes, a few
LEMO-style frames in camera coordinates) and a small synthetic SMPL-X model file: the 79-D items decode back to the
fixture's bodies, training runs, guided sampling and the metrics run on SMPL-X vertices, the CLI flags reach the
config and a half-given or incomplete route fails with a message that names what is missing."""

import argparse
import dataclasses
import json
import pickle
import shutil

import numpy as np
import pytest
import trimesh

from sdjax import train as train_lib
from sdjax.bodies import load_smplx, smplx_forward
from sdjax.bodies._fixtures import random_smplx_arrays
from sdjax.data.prox import PROX_BODY_PARTS, smplx_params_to_world

# scene: a 4 x 4 m floor (z = 0; a slab below it in the SDF) and a 0.5 m cube seat, in the PROX world frame
BOXES = [((0.0, 0.0, -1.0), (4.0, 4.0, 2.0)), ((1.0, 0.5, 0.25), (0.5, 0.5, 0.5))]
SDF_LO, SDF_HI, SDF_DIM = (-2.5, -2.5, -0.5), (2.5, 2.5, 2.5), 24


def _box_sdf(q, c, s):
    d = np.abs(q - np.asarray(c)) - np.asarray(s) / 2
    return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)


def _cam2world(k):
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(1.9 + k, [1.0, 0.3, 0.2])[:3, :3]
    T[:3, 3] = [0.7 - k, -1.2, 1.5]
    return T


def _write_smplx(d):
    """SMPLX_NEUTRAL.npz: the official keys, with a 1.6 m ellipsoid as template (so normals make sense)."""
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices) * [0.2, 0.15, 0.8]
    arrs = random_smplx_arrays(0, n_vertices=len(v), n_faces=len(m.faces))
    arrs["v_template"], arrs["f"] = v, np.asarray(m.faces, np.uint32)
    np.savez(d / "SMPLX_NEUTRAL.npz", **arrs)
    return v


def _world_params(rng, n, start):
    """n frames of one walking sequence in the world: betas fixed, transl moving 5 cm per frame along x."""
    betas = rng.normal(0, 1, 10)
    out = []
    for i in range(n):
        out.append(dict(transl=np.array([start[0] + 0.05 * i, start[1], 0.82]),
                        global_orient=np.array([0, 0, 0.3 + 0.1 * i]), betas=betas, body_pose=rng.normal(0, 0.05, 63)))
    return out


@pytest.fixture(scope="module")
def fixture(tmp_path_factory):
    root = tmp_path_factory.mktemp("smplx_prox")
    smplx_dir, prox = root / "smplx", root / "prox"
    smplx_dir.mkdir()
    for sub in ("scenes", "cam2world", "sdf", "body_segments"):
        (prox / sub).mkdir(parents=True)
    template = _write_smplx(smplx_dir)
    model = load_smplx(str(smplx_dir), "neutral", num_pca_comps=12)
    low = np.flatnonzero(template[:, 2] < -0.6)  # contact parts: the bottom of the ellipsoid, split by x and y
    for k, p in enumerate(PROX_BODY_PARTS):
        ids = low[(np.arange(len(low)) % len(PROX_BODY_PARTS)) == k]
        json.dump({"verts_ind": ids.tolist(), "faces_ind": [0]}, open(prox / "body_segments" / f"{p}.json", "w"))
    c = [SDF_LO[i] + (np.arange(SDF_DIM) + 0.5) * (SDF_HI[i] - SDF_LO[i]) / SDF_DIM for i in range(3)]
    q = np.stack(np.meshgrid(*c, indexing="ij"), -1)
    sdf = np.min([_box_sdf(q, *b) for b in BOXES], 0).astype(np.float32)
    rng = np.random.default_rng(0)
    world = {}
    for k, (scene, seqs) in enumerate((("SceneA", (7, 6)), ("SceneB", (5,)))):
        floor = trimesh.Trimesh([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], [[0, 1, 2], [0, 2, 3]])  # a scan
        seat = trimesh.creation.box(extents=BOXES[1][1],
                                    transform=trimesh.transformations.translation_matrix(BOXES[1][0]))
        mesh = trimesh.util.concatenate([floor, seat])
        mesh.visual.vertex_colors = np.tile([200, 100 + 50 * k, 30, 255], (len(mesh.vertices), 1)).astype(np.uint8)
        mesh.export(prox / "scenes" / f"{scene}.ply")
        T = _cam2world(k)
        json.dump(T.tolist(), open(prox / "cam2world" / f"{scene}.json", "w"))
        json.dump({"min": list(SDF_LO), "max": list(SDF_HI), "dim": SDF_DIM},
                  open(prox / "sdf" / f"{scene}.json", "w"))
        np.save(prox / "sdf" / f"{scene}_sdf.npy", sdf.reshape(-1))
        world[scene] = []
        for si, n in enumerate(seqs):
            frames = _world_params(rng, n, (-1.0 + 0.2 * si, -0.5 * si))
            world[scene] += frames
            for fi, w in enumerate(frames):  # LEMO stores camera coordinates: move the body by inv(cam2world)
                pelvis = np.asarray(smplx_forward(model, transl=w["transl"], betas=w["betas"]).joints[0])
                tc, oc = smplx_params_to_world(np.linalg.inv(T), w["transl"], w["global_orient"], pelvis)
                fit = {k2: np.asarray(v2, np.float32)[None] for k2, v2 in
                       dict(transl=tc, global_orient=oc, betas=w["betas"], body_pose=w["body_pose"],
                            left_hand_pose=np.zeros(12), right_hand_pose=np.zeros(12), jaw_pose=np.zeros(3),
                            expression=np.zeros(10)).items()}
                p = prox / "PROX_temporal" / "PROXD_temp" / f"{scene}_0003{si}_01" / "results" / f"s001_frame_{fi:05d}"
                p.mkdir(parents=True)
                pickle.dump(fit, open(p / "000.pkl", "wb"))
    return dict(smplx=smplx_dir, prox=prox, world=world, model=model)


def _overrides(fx, **extra):
    base = {"data.smplx_dir": str(fx["smplx"]), "data.prox_dir": str(fx["prox"]), "data.train_scenes": "SceneA",
            "data.test_scenes": "SceneB", "data.scene_points": 4096, "data.guide_points": 512, "data.test_refs": 3,
            "diffusion.steps": 20, "model.encoder": "pointnet", "model.num_tokens": 4, "model.n_points": 256,
            "model.d_model": 32, "model.num_heads": 1, "model.dim_head": 16, "model.encoder_width": 0.25,
            "train.batch_size": 4, "train.steps": 3, "train.log_every": 1}
    base.update(extra)
    return base


def _verts(model, x):
    out = smplx_forward(model, transl=x[:3], global_orient=x[3:6], betas=x[6:16], body_pose=x[16:])
    return np.asarray(out.vertices)


def test_pose_items_decode_to_the_fixture_bodies(fixture):
    import experiments
    from sdjax.tasks.human.prox_data import ProxTrainData

    cfg = experiments.load_config("pose_scenes", "cpu", _overrides(fixture))
    assert cfg.model.d_x == 79 and cfg.data.train_scenes == ("SceneA",)
    data = experiments.get("pose_scenes").train_data(cfg)
    assert isinstance(data, ProxTrainData) and len(data) == 13 and data.metadata()["body"] == "smplx"
    scene = data.scenes[0]
    assert scene.points.shape == (4096, 3) and scene.colors.shape == (4096, 3) and len(scene.seq_names) == 2
    # centred frame: xy box centre at 0, the floor (1st percentile of heights) at z = 0
    np.testing.assert_allclose(scene.offset, [0.0, 0.0, 0.0], atol=0.05)
    assert abs(np.percentile(scene.points[:, 2], 1)) < 1e-6
    model = fixture["model"]
    off = scene.offset.astype(np.float64)
    for x, w in zip(scene.frames, fixture["world"]["SceneA"]):  # same order: sequences, then frames
        want = _verts(model, np.concatenate([w["transl"], w["global_orient"], w["betas"], w["body_pose"]])) - off
        np.testing.assert_allclose(_verts(model, x.astype(np.float64)), want, atol=2e-4)
        np.testing.assert_allclose(x[6:], np.concatenate([w["betas"], w["body_pose"]]), atol=1e-5)
    b = data.batch(np.random.default_rng(0), 4)
    assert b["x"].shape == (4, 1, 79) and b["points"].shape == (4, 256, 6) and np.all(np.abs(b["x"]) <= 1.0)
    # without rotation the normalised items decode exactly to the scene's frames
    flat = ProxTrainData(data.scenes, data.body, n_points=256, rotate=False, xmin=data.xmin, xmax=data.xmax)
    x = flat.batch(np.random.default_rng(1), 6)["x"][:, 0]
    dec = (x + 1.0) * 0.5 * (flat.xmax - flat.xmin) + flat.xmin
    dist = np.abs(dec[:, None] - scene.frames[None]).max(-1).min(1)
    assert np.all(dist < 1e-4), dist
    # the pelvis-aware z-rotation moves the whole posed body rigidly (SMPL-X rotates about the pelvis)
    th = 1.3
    xr = data._rotate(scene.frames[:1].astype(np.float64)[:, None], np.array([th]))[0, 0]
    Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    v0 = _verts(model, scene.frames[0].astype(np.float64))
    np.testing.assert_allclose(_verts(model, xr), v0 @ Rz.T, atol=2e-4)


def test_pose_route_trains_samples_and_scores_smplx(fixture, tmp_path):
    import experiments

    mod = experiments.get("pose_scenes")
    cfg = experiments.load_config("pose_scenes", "cpu", _overrides(fixture))
    data = mod.train_data(cfg)
    res = train_lib.train(cfg, data, out_dir=tmp_path, progress=False, save=False)
    assert len(res.history) == 3 and np.isfinite(res.history[-1]["loss"])
    loaded = train_lib.LoadedModel(cfg=cfg, model=res.model, params=res.state.params, stats=res.state.stats,
                                   step=3, meta=data.metadata())
    args = argparse.Namespace(samples=6, sample_batch=6, scale=2.5, seed=0, results=False)
    out = mod.evaluate(cfg, loaded, args)
    assert out["body"] == "smplx" and out["rooms"] == 1 and out["per_room"][0]["room"] == "SceneB"
    assert out["test_data"]["poses"] == 3  # the test scene's LEMO reference frames, scored with the same metrics
    for name in ("with_guidance", "without_guidance"):
        m = out[name]
        assert m["body"] == "smplx" and m["finite"] == 1.0
        for k in ("apd_transl", "apd_params", "apd_markers", "non_collision", "non_collision_sdf", "contact"):
            assert np.isfinite(m[k]), (name, k, m[k])
        assert 0.0 <= m["non_collision"] <= 1.0 and 0.0 <= m["contact"] <= 1.0
    assert out["_poses"][0]["with_guidance"].shape == (6, 79)
    # same keys: guidance (A6 + A7 on the SMPL-X vertices against the PROX SDF) lowers the collision objective
    assert out["with_guidance"]["objective_collision"] < out["without_guidance"]["objective_collision"]
    rec = mod.write_results(out, cfg, tmp_path / "pose.json", tmp_path / "human.md")
    assert rec["body"] == "smplx" and rec["config"]["data.test_scenes"] == ["SceneB"]
    md = (tmp_path / "human.md").read_text()
    assert "Body: **smplx**" in md and "PROX test scene" in md and "--smplx-dir" in md


def test_motion_windows_and_batches(fixture):
    import experiments

    cfg = experiments.load_config("motion_scenes", "cpu", _overrides(
        fixture, **{"model.horizon": 4, "data.min_travel": 0.1, "data.observation": "true"}))
    assert cfg.model.d_x == 79
    data = experiments.get("motion_scenes").train_data(cfg)
    # windows of 4 frames inside one sequence (7 + 6 frames -> 4 + 3 windows), each travelling 0.15 m >= 0.1
    assert len(data) == 7 and set(data.items[:, 1].tolist()) == {0, 1, 2, 3, 7, 8, 9}
    b = data.batch(np.random.default_rng(0), 3)
    assert b["x"].shape == (3, 4, 79) and b["obs_mask"][:, 0].all() and not b["obs_mask"][:, 1:].any()
    np.testing.assert_array_equal(b["obs_values"][:, 0], b["x"][:, 0])
    far = experiments.load_config("motion_scenes", "cpu", _overrides(
        fixture, **{"model.horizon": 4, "data.min_travel": 0.5}))
    with pytest.raises(ValueError, match="travelling >= 0.5 m"):
        experiments.get("motion_scenes").train_data(far)


def test_motion_metrics_run_on_smplx_vertices(fixture):
    import experiments
    from experiments import _human as H
    from sdjax.tasks.human import motion as M
    from sdjax.tasks.human import pose as P

    cfg = experiments.load_config("motion_scenes", "cpu", _overrides(fixture, **{"model.horizon": 4,
                                                                                 "data.min_travel": 0.1}))
    (scene,) = H.prox_scenes(cfg, "test", horizon=4, min_travel=0.1, n_refs=2)
    body = H.route_body(cfg)
    assert scene.poses.shape == (2, 4, 79) and scene.sdf is not None
    assert H.prox_scenes(cfg, "train")[0].poses.shape == (0, 79)  # training scenes keep no reference items
    m = M.motion_metrics(body, scene.poses, scene.sdf, scene.points, P.marker_indices(body))
    assert np.isfinite(m["objective_smoothness"]) and 0.0 <= m["non_collision"] <= 1.0
    sunk = scene.poses.copy()
    sunk[..., 2] -= 0.5  # half a metre into the floor slab
    ms = M.motion_metrics(body, sunk, scene.sdf, scene.points, P.marker_indices(body))
    assert ms["objective_collision"] > m["objective_collision"] + 0.1
    assert ms["non_collision_sdf"] < m["non_collision_sdf"]


def test_cli_flags_reach_the_config_and_errors_are_clear(fixture, tmp_path):
    import experiments
    from sdjax.cli import _common
    from sdjax.cli.eval import with_data_overrides

    argv = ["--exp", "pose_scenes", "--smplx-dir", str(fixture["smplx"]), "--prox-dir", str(fixture["prox"]),
            "--data.train_scenes", "SceneA", "--data.test_scenes", "SceneB"]
    parser, mod = _common.experiment_parser("sdjax-train", "", argv)
    cfg = _common.resolve_config(parser.parse_args(argv), "sdjax-train")
    assert cfg.data.smplx_dir == str(fixture["smplx"]) and cfg.data.prox_dir == str(fixture["prox"])
    assert cfg.model.d_x == 79 and cfg.data.test_scenes == ("SceneB",)
    # only one of the two folders
    one = ["--exp", "motion_scenes", "--prox-dir", str(fixture["prox"])]
    parser, _ = _common.experiment_parser("sdjax-train", "", one)
    with pytest.raises(SystemExit) as e:
        _common.resolve_config(parser.parse_args(one), "sdjax-train")
    assert "--prox-dir was given without --smplx-dir" in str(e.value.code)
    with pytest.raises(ValueError, match="--lemo-dir belongs to the SMPL-X route"):
        experiments.load_config("pose_scenes", None, {"data.lemo_dir": "/x"})
    # a PROX folder without a scene's SDF grid: the message names the file and the expected layout
    broken = tmp_path / "prox"
    shutil.copytree(fixture["prox"], broken)
    (broken / "sdf" / "SceneB_sdf.npy").unlink()
    bad = argv[:5] + [str(broken)] + argv[6:]
    parser, _ = _common.experiment_parser("sdjax-train", "", bad)
    with pytest.raises(SystemExit) as e:
        _common.resolve_config(parser.parse_args(bad), "sdjax-train")
    msg = str(e.value.code)
    assert f"missing {broken / 'sdf' / 'SceneB_sdf.npy'}" in msg and "PROX folder layout" in msg
    # a SMPL-X folder without the model file of the gender
    with pytest.raises(SystemExit) as e:
        gender = argv + ["--data.gender", "female"]
        parser, _ = _common.experiment_parser("sdjax-train", "", gender)
        _common.resolve_config(parser.parse_args(gender), "sdjax-train")
    assert "SMPLX_FEMALE" in str(e.value.code)
    # sdjax-eval: the flags reach a checkpoint's config; a built-in-body model cannot take the SMPL-X route
    ev = argv + ["--ckpt", "unused"]
    parser, mod = _common.experiment_parser("sdjax-eval", "", ev)
    parser.add_argument("--ckpt")
    builtin = train_lib.LoadedModel(cfg=experiments.load_config("pose_scenes"), model=None, params=None,
                                    stats=None, step=0)
    with pytest.raises(SystemExit) as e:
        with_data_overrides(mod, builtin, parser.parse_args(ev))
    assert "d_x=27" in str(e.value.code) and "d_x=79" in str(e.value.code)
    smplx = dataclasses.replace(builtin, cfg=cfg)
    other = tmp_path / "prox_copy"
    shutil.copytree(fixture["prox"], other)
    moved = with_data_overrides(mod, smplx, parser.parse_args(ev[:5] + [str(other)] + ev[6:]))
    assert moved.cfg.data.prox_dir == str(other) and moved.cfg.model == cfg.model
    with pytest.raises(SystemExit) as e:
        with_data_overrides(mod, smplx, parser.parse_args(ev[:5] + [str(tmp_path / "nowhere")] + ev[6:]))
    assert "nowhere is not a folder" in str(e.value.code)


def test_motion_route_samples_with_start_frame_and_scores_smplx(fixture, tmp_path):
    import experiments

    mod = experiments.get("motion_scenes")
    cfg = experiments.load_config("motion_scenes", "cpu", _overrides(fixture, **{
        "model.horizon": 4, "data.min_travel": 0.1, "data.observation": "true", "train.steps": 1,
        "diffusion.steps": 8}))
    data = mod.train_data(cfg)
    res = train_lib.train(cfg, data, out_dir=tmp_path, progress=False, save=False)
    loaded = train_lib.LoadedModel(cfg=cfg, model=res.model, params=res.state.params, stats=res.state.stats,
                                   step=1, meta=data.metadata())
    args = argparse.Namespace(samples=3, cases_per_room=1, scale=2.5, seed=0, results=False)
    out = mod.evaluate(cfg, loaded, args)
    assert out["body"] == "smplx" and out["with_guidance"]["body"] == "smplx" and out["cases"] == 1
    assert out["per_case"][0]["start_kind"].startswith("SceneB_")  # the start frame comes from a LEMO window
    mot = out["_motions"][0]["with_guidance"]
    assert mot.shape == (3, 4, 79) and np.isfinite(out["with_guidance"]["objective_smoothness"])
    # the observed first frame is inpainted: every sample starts at the chosen LEMO frame
    np.testing.assert_allclose(mot[:, 0], np.broadcast_to(mot[0, 0], (3, 79)), atol=1e-4)
    from experiments import _human as H

    (scene,) = H.prox_scenes(cfg, "test")
    assert np.abs(scene.frames - mot[0, 0]).max(1).min() < 1e-4
