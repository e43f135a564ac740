"""``sdjax-eval --figures``: the command writes the experiment's figures next to eval.json, and every task's
``figures(cfg, res, out_dir)`` draws from an evaluation result (hand-made results here, no training)."""

import json
import types

import numpy as np

import experiments


def test_eval_cli_writes_figures_next_to_the_table(tmp_path):
    from sdjax import train
    from sdjax.cli import eval as eval_cli

    cfg = experiments.load_config("toy2d", "tiny", {"train.steps": 2, "train.ckpt_every": 2, "data.test_scenes": 8})
    train.train(cfg, experiments.get("toy2d").train_data(cfg), out_dir=tmp_path / "run", progress=False)
    out = tmp_path / "eval" / "eval.json"
    eval_cli.main(["--exp", "toy2d", "--ckpt", str(tmp_path / "run"), "--out", str(out), "--figures",
                   "--samples-per-scene", "1"])
    rec = json.loads(out.read_text())
    assert rec["figures"] == [str(tmp_path / "eval" / "toy2d_samples.png"), str(tmp_path / "eval" / "toy2d_samples.npz")]
    assert (tmp_path / "eval" / "toy2d_samples.png").stat().st_size > 1000
    from sdjax.viz import load_result

    r = load_result(tmp_path / "eval" / "toy2d_samples.npz")  # the guided samples of one scene, for sdjax-view
    assert str(r["kind"]) == "path" and r["path"].shape == (1, cfg.model.horizon, 2)


def test_grasp_figures_one_grid_per_setting(tmp_path):
    q = np.zeros((2, 33))
    q[:, 3:9] = [1, 0, 0, 0, 1, 0]
    q[:, 0:3] = [0.0, 0.1, -0.3]
    g = {"qpos": q, "object_name": np.array(["sphere", "cube"]), "success": np.array([True, False]),
         "penetration_mm": np.array([0.0, 3.0])}
    mod = experiments.get("grasp_multidex")
    paths = mod.figures(mod.CONFIG, {"_grasps": {"without_guidance": g, "with_guidance": g}}, tmp_path, max_faces=300)
    assert [p.name for p in paths] == ["grasps_without_guidance.png", "grasps_with_guidance.png"]
    assert all(p.is_file() for p in paths)


def test_path_figures_top_view_per_scene(tmp_path):
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform(-2, 2, (2, 300, 3)) * [1, 1, 0.5], rng.uniform(0, 1, (2, 300, 3))], -1)
    ep = types.SimpleNamespace(scene_idx=np.array([0, 0, 1]), points=pts.astype(np.float32),
                               names=["sceneA", "sceneB"], goal=np.ones((3, 2), np.float32))
    traj = np.stack([np.linspace([-1, -1], [1, 1], 151)] * 3)
    res = {"_episodes": ep, "_result": {"traj": traj, "success": np.array([True, False, True])},
           "optimizer_scale": 1.0, "planner_scale": 0.2, "method": "ddpm"}
    mod = experiments.get("path_scenes")
    paths = mod.figures(mod.CONFIG, res, tmp_path, label="with_guidance")
    assert [p.name for p in paths] == ["paths_with_guidance_sceneA.png", "paths_with_guidance_sceneB.png"]
    assert all(p.is_file() for p in paths)


def test_pose_figures_bodies_in_the_room(tmp_path):
    from sdjax.bodies.builtin import standing_pose
    from sdjax.tasks.human.pose import PoseRoom

    rng = np.random.default_rng(0)
    room = PoseRoom("room0600", rng.uniform(-2, 2, (2000, 3)).astype(np.float32) * [1, 1, 0.5] + [0, 0, 1],
                    rng.integers(0, 255, (2000, 3)).astype(np.uint8), (), 0.0, (-2, 2, -2, 2),
                    np.zeros((0, 27), np.float32), np.zeros(0, "U5"))
    x = np.stack([standing_pose(), standing_pose()]).astype(np.float32)
    x[1, :2] += 0.5
    mod = experiments.get("pose_scenes")
    paths = mod.figures(mod.CONFIG, {"_rooms": [room], "_poses": [{"with_guidance": x}]}, tmp_path)
    assert [p.name for p in paths] == ["poses_room0600_with_guidance.png"] and paths[0].is_file()


def test_arm_figures_frame_strips(tmp_path):
    mod = experiments.get("arm_franka")
    assert mod.figures(mod.CONFIG, {}, tmp_path) == []  # evaluate adds plans only with --figures
    q = np.linspace(np.zeros(7), np.full(7, 0.5), 65)[None]
    plans = {"qpos": q, "scene_points": np.random.default_rng(0).uniform(0, 1, (1, 200, 3)),
             "goal_xyz": np.array([[0.5, 0.0, 0.5]]), "collided": np.array([False]), "min_clearance": np.array([0.05]),
             "start_dist": np.array([1.3]), "final_dist": np.array([0.1])}
    paths = mod.figures(mod.CONFIG, {"_plans": plans}, tmp_path, label="with_guidance", frames=3)
    assert [p.name for p in paths] == ["arm_with_guidance_0.png"] and paths[0].is_file()
