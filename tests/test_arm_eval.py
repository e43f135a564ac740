"""Arm evaluation plumbing: test problems, partial datasets, the OMPL baseline, and the results files."""

import importlib.util
import pickle
from pathlib import Path

import numpy as np
import pytest

from experiments import arm_franka
from sdjax.data import fk2plan as fp
from sdjax.data import tabletop as tt
from sdjax.robots import franka

_spec = importlib.util.spec_from_file_location("arm_eval", Path(__file__).parent.parent / "evals" / "arm_eval.py")
arm_eval = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(arm_eval)


def _empty_scene():
    K = 8
    pos = np.zeros((K, 3))
    pos[:, 2] = -10.0
    return tt.TabletopScene(np.full(K, tt.EMPTY, np.int32), pos, np.zeros((K, 3)), np.zeros(K), 0)


def test_sample_problems_are_far_apart_pairs_of_given_configs():
    rng = np.random.default_rng(0)
    qs = rng.uniform(-1, 1, (20, 7)).astype(np.float32)
    pr = fp.sample_problems(qs, 30, np.random.default_rng(1), min_joint_dist=1.5)
    assert pr.shape == (30, 2, 7)
    d = np.linalg.norm(pr[:, 0] - pr[:, 1], axis=-1)
    assert d.min() >= 1.5
    # Every start and goal is one of the given configurations, and no pair repeats.
    for q in pr.reshape(-1, 7):
        assert np.abs(qs - q).sum(1).min() == 0
    assert len({p.tobytes() for p in pr}) == 30
    # Two configurations closer than the minimum distance give no problem; n = 0 gives none.
    assert fp.sample_problems(np.zeros((2, 7), np.float32), 5, rng, 1.0).shape == (0, 2, 7)
    assert fp.sample_problems(qs, 0, rng, 1.0).shape == (0, 2, 7)


def _write_part(out, i, trajs, problems):
    (out / "parts").mkdir(parents=True, exist_ok=True)
    r = {"scene": tt.generate_scene(i).to_dict(), "pcd": np.full((64, 6), i, np.float32),
         "trajs": [(np.zeros((2, 7), np.float32), t) for t in trajs], "problems": problems,
         "stats": {"attempts": len(trajs), "plan_fail": 0, "invalid": 0, "short": 0, "plan_s": [0.5] * len(trajs)}}
    with open(out / "parts" / f"{fp.scene_id(i)}.pkl", "wb") as f:
        pickle.dump(r, f)


def test_test_only_generation_makes_only_the_test_scenes(tmp_path, monkeypatch):
    """``test_only`` runs the worker on the test scenes alone; a later full run adds the training scenes."""
    cfg = fp.GenConfig(n_scenes=4, n_train_scenes=2, traj_per_scene=1, test_problems=2)
    ran = []

    def fake_worker(args):
        i, _, out = args
        ran.append(i)
        _write_part(Path(out), i, [], np.zeros((2, 2, 7), np.float32))
        return i

    monkeypatch.setattr(fp, "_worker", fake_worker)
    info = fp.generate_dataset(tmp_path, cfg, workers=1, progress=False, test_only=True)
    assert ran == [2, 3] and info["test_scenes"] == [fp.scene_id(2), fp.scene_id(3)] and info["n_test_problems"] == 4
    assert info["train_scenes"] == [] and info["missing_scenes"] == [fp.scene_id(0), fp.scene_id(1)]
    info = fp.generate_dataset(tmp_path, cfg, workers=1, progress=False)
    assert ran == [2, 3, 0, 1] and info["missing_scenes"] == []


def test_partial_dataset_keeps_split_and_test_problems(tmp_path):
    """Scenes 0-2 train (scene 1 never finished), 3-4 test; scene 3 has problems, scene 4 only a trajectory."""
    cfg = fp.GenConfig(n_scenes=5, n_train_scenes=3, traj_per_scene=1, test_problems=2)
    tra = np.linspace(0, 1, 70)[:, None].repeat(7, 1).astype(np.float32)
    pr = np.arange(28, dtype=np.float32).reshape(2, 2, 7)
    _write_part(tmp_path, 0, [tra], np.zeros((0, 2, 7)))
    _write_part(tmp_path, 2, [tra], np.zeros((0, 2, 7)))
    _write_part(tmp_path, 3, [], pr)
    _write_part(tmp_path, 4, [tra + 1], np.zeros((0, 2, 7)))
    info = fp.write_fk2plan(tmp_path, cfg)
    assert info["missing_scenes"] == [fp.scene_id(1)] and info["n_test_problems"] == 2
    data = fp.load_fk2plan(tmp_path)
    train, test = data.split(3)
    # By index, scene 3 would become a training scene; the generator's lists keep it a test scene.
    assert train == [fp.scene_id(0), fp.scene_id(2)] and test == [fp.scene_id(3), fp.scene_id(4)]
    np.testing.assert_array_equal(data.problems[fp.scene_id(3)], pr)
    sids, q0, qg = arm_franka.test_cases(data, 3, cases_per_scene=64)
    assert sids.tolist() == [fp.scene_id(3)] * 2 + [fp.scene_id(4)]
    np.testing.assert_array_equal(q0[:2], pr[:, 0])
    np.testing.assert_array_equal(qg[:2], pr[:, 1])
    np.testing.assert_array_equal(q0[2], tra[0] + 1)  # no problems: the trajectory's first and last frames
    np.testing.assert_array_equal(qg[2], tra[-1] + 1)
    sids1, _, _ = arm_franka.test_cases(data, 3, cases_per_scene=1, max_scenes=1)
    assert sids1.tolist() == [fp.scene_id(3)]
    with open(tmp_path / "test_problems.pkl", "wb") as f:
        pickle.dump({fp.scene_id(3): np.zeros((2, 7))}, f)
    with pytest.raises(ValueError, match=r"expected \(P, 2, 7\)"):
        fp.load_fk2plan(tmp_path)


def test_ompl_baseline_solves_free_space_and_rejects_colliding_goal():
    model = franka.load_franka()
    q0 = franka.Q_READY
    goal = q0 + np.array([0.9, 0.3, 0.0, 0.4, 0.0, -0.3, 0.0], np.float32)
    # Second problem: the same goal, but a box sits where the goal puts the end effector.
    import jax.numpy as jnp

    pg, _ = franka.ee_pose(model, jnp.asarray(goal))
    blocked = _empty_scene()
    blocked.kind[0], blocked.pos[0], blocked.size[0] = tt.BOX, np.asarray(pg), [0.05, 0.05, 0.05]
    ok, t = fp.solve_problems([_empty_scene(), blocked], np.stack([q0, q0]), np.stack([goal, goal]),
                              time_limit=1.0)
    assert ok.tolist() == [True, False]
    assert t.shape == (2,) and 0 < t[0] < 1.0
    with pytest.raises(ValueError, match=r"\(C, 7\)"):
        fp.solve_problems([_empty_scene()], q0[None, :6], goal[None], time_limit=0.1)


def _record(machine, success, episodes=4, **kw):
    return {"experiment": "arm_franka", "machine": machine, "episodes": episodes, "scenes": 1, "success": success,
            "collision_rate": 0.25, "success_collision_free": success - 0.25, "avg_steps": 120.5, "wall_s": 12.0,
            "wall_s_per_episode": 3.0, "sampler": "ddpm", "diffusion_steps": 30, "guidance": "all_frame_exp",
            "guidance_scale": 0.2, "command": f"sdjax-eval on {machine}", "date": "2026-01-01",
            "ompl": {"cases": episodes, "success": 1.0, "mean_plan_s": 0.4}, **kw}


def test_merge_keeps_checkpoint_steps_apart(tmp_path):
    path = tmp_path / "arm_franka.json"
    arm_eval.merge(_record("cpu", 0.5, checkpoint="runs/arm_small", step=2925), None, path)
    top = arm_eval.merge(_record("cpu", 0.75, checkpoint="runs/arm_small", step=6550), None, path)
    assert sorted(r["step"] for r in top["runs"]) == [2925, 6550]
    top = arm_eval.merge(_record("cpu", 0.625, checkpoint="runs/arm_small", step=6550), None, path)
    assert sorted((r["step"], r["success"]) for r in top["runs"]) == [(2925, 0.5), (6550, 0.625)]
    md = arm_eval.render(top)
    assert "| cpu | `arm_small@2925` | 4 | 1 | 0.500 |" in md and "| cpu | `arm_small@6550` | 4 | 1 | 0.625 |" in md


def test_merge_prefers_gpu_run_and_renders_numbers(tmp_path):
    path = tmp_path / "arm_franka.json"
    arm_eval.merge(_record("cpu", 0.5), None, path)
    top = arm_eval.merge(_record("h100", 0.75, episodes=2560, wall_s=41.5), None, path)
    assert top["machine"] == "h100" and top["success"] == 0.75 and len(top["runs"]) == 2
    top = arm_eval.merge(_record("cpu", 0.25), None, path)  # a newer CPU run replaces the older one
    assert top["machine"] == "h100" and [r["success"] for r in top["runs"]] == [0.75, 0.25]
    md = arm_eval.render(top)
    assert "| h100 | - | 2560 | 1 | 0.750 | 0.250 |" in md and "| cpu | - | 4 | 1 | 0.250 |" in md
    assert "small subset with a small model" in md and "4 cases of 1 unseen scenes" in md
    assert "2560 episodes in 41.5 s (meets all 2560 in < 60 s)" in md
    assert "below the 90% goal" in md
    # A separate OMPL record replaces the run's and must cover the same number of problems.
    ompl = {"cases": 4, "success": 0.5, "mean_plan_s": 1.25, "success_per_case": [1, 0, 1, 0], "command": "x"}
    top = arm_eval.merge(_record("cpu", 0.5, ompl=None), ompl, path)
    cpu = [r for r in top["runs"] if r["machine"] == "cpu"][0]
    assert cpu["ompl"]["mean_plan_s"] == 1.25 and "success_per_case" not in cpu["ompl"]
    top = arm_eval.merge(_record("cpu", 0.125, sampler="ddim", ddim_steps=5), None, path)  # kept beside DDPM
    assert [(r["machine"], r["sampler"]) for r in top["runs"]] == [("h100", "ddpm"), ("cpu", "ddpm"), ("cpu", "ddim")]
    assert "| DDIM 5 |" in arm_eval.render(top)
    with pytest.raises(ValueError, match="same problems"):
        arm_eval.merge(_record("cpu", 0.5, episodes=3), ompl, path)
    # Collision-guide variants (chord points, inner steps) are kept beside each other, not replaced.
    n = len(top["runs"])
    arm_eval.merge(_record("cpu", 0.5, collision_scale=1.0), None, path)
    top = arm_eval.merge(_record("cpu", 0.5, collision_scale=1.0, collision_chord=8, collision_inner=8), None, path)
    assert len(top["runs"]) == n + 2
    assert "(margin None m, chord 8, inner 8)" in arm_eval.render(top)
    kw = dict(collision_scale=1.0, collision_chord=8, collision_inner=4, collision_t_max=0)
    arm_eval.merge(_record("cpu", 0.5, collision_margin=0.015, collision_clip=0.2, **kw), None, path)
    top = arm_eval.merge(_record("cpu", 0.5, collision_margin=0.015, collision_clip=0.2, collision_relax=True, **kw),
                         None, path)
    assert len(top["runs"]) == n + 4
    md = arm_eval.render(top)
    assert "(margin 0.015 m, chord 8, inner 4, t <= 0, clip 0.2)" in md
    assert "(margin 0.015 m, chord 8, inner 4, t <= 0, clip 0.2, relaxed margin)" in md
    # The headline is a run that meets the goals where one exists: here the collision-guided GPU run
    # (collision 0.03) over the goal-only one (0.25), though goal-only runs come first otherwise.
    assert not arm_eval.meets_goals(top["runs"][0])
    top = arm_eval.merge(_record("h200", 0.95, episodes=2560, wall_s=33.8, collision_rate=0.03, collision_scale=1.0),
                         None, path)
    assert top["machine"] == "h200" and top["collision_rate"] == 0.03 and arm_eval.meets_goals(top)
    assert top["runs"][1]["machine"] == "h100" and not arm_eval.meets_goals(top["runs"][1])


def test_plan_clearance_section_renders_the_sweep(tmp_path):
    path = tmp_path / "pc.json"
    assert arm_eval.plan_clearance_section(path) == []
    row = {"setting": "goal+col1+chord8", "near_collided": 0.25, "chord_collided": 0.125,
           "near_or_chord_collided": 0.3125, "near_clearance_median_m": 0.064, "plan_collided": 0.5,
           "final_dist_mean_rad": 0.62}
    path.write_text('{"cases": 16, "scenes": 2, "rows": [%s]}' % __import__("json").dumps(row))
    md = "\n".join(arm_eval.plan_clearance_section(path))
    assert "| `goal+col1+chord8` | 25.0 % | 12.5 % | 31.2 % | 6.4 | 50.0 % | 0.62 |" in md


@pytest.fixture(scope="module")
def tiny_loaded():
    from sdjax import config as C
    from sdjax import train as T

    cfg = C.replace(arm_franka.CONFIG, {"model.encoder": "pointnet", "model.num_tokens": 4, "model.d_model": 32,
                                        "model.nblocks": 1, "model.num_heads": 2, "model.dim_head": 16,
                                        "model.encoder_width": 0.25, "model.n_points": 128, "data.n_points": 128})
    model, state, _ = T.init_state(cfg)
    return T.LoadedModel(cfg=cfg, model=model, params=state.params, stats=state.stats, step=0)


def test_plan_fn_inpaints_state_clips_x0_and_guidance_pulls_to_goal(tiny_loaded):
    import jax
    import jax.numpy as jnp
    from flax import nnx

    from sdjax.tasks.arm.objectives import goal_guide

    rng = np.random.default_rng(0)
    pts = jnp.asarray(rng.uniform(-0.5, 0.5, (3, 128, 3)), jnp.float32)
    x_now = jnp.asarray(rng.uniform(-0.5, 0.5, (3, 7)), jnp.float32)
    goal = jnp.asarray(rng.uniform(-0.5, 0.5, (3, 7)), jnp.float32)
    key = jax.random.PRNGKey(0)
    dists, plans = [], []
    for guide in (None, goal_guide("last_frame", scale=50.0), goal_guide("last_frame", scale=50.0, inner_steps=3)):
        module, plan_fn = arm_franka.make_plan_fn(tiny_loaded, guide, 65, sampler="ddim", ddim_steps=4, clip_x0=1.0)
        gd, st = nnx.split(module)

        @jax.jit
        def run(st, pts, x, g, k):
            return plan_fn((st, nnx.merge(gd, st).condition(pts)), x, g, k)

        plan = np.asarray(run(st, pts, x_now, goal, key))
        assert plan.shape == (3, 65, 7)
        np.testing.assert_allclose(plan[:, 0], np.asarray(x_now), atol=1e-6)  # frame 0 = the current state
        dists.append(np.abs(plan[:, -1] - np.asarray(goal)).mean())
        plans.append(plan)
    # x0 clipped to [-1, 1]; the last steps add at most the guidance clip and a small noise.
    assert np.abs(plans[0]).max() <= 1.05 and np.abs(plans[1]).max() <= 1.5
    assert dists[1] < dists[0] - 0.1  # the same noise, steered towards the goal
    assert dists[2] < dists[1] - 0.2  # three clipped steps per denoising step reach further than one


def test_merge_keeps_compacting_and_one_program_loops_apart(tmp_path):
    """The same planner with and without the compacting loop: two rows (their wall times differ), the loop and
    the batch sizes named in the table, and the model's training data taken from its own config."""
    path = tmp_path / "arm_franka.json"
    model = {"encoder": "pointnet", "d_model": 128, "train_steps": 2700, "batch_size": 16,
             "trained_on": {"data_dir": "runs/fk2plan_small", "train_scenes": 8, "trajectories": 160}}
    kw = dict(checkpoint="runs/arm_small", step=2700, model=model, data={"dir": "runs/fk2plan_dev"})
    arm_eval.merge(_record("cpu", 0.5, wall_s=900.0, compaction=None, **kw), None, path)
    comp = {"segment": 25, "factor": 4, "min_batch": 8, "sizes_steps": [[[96, 75], [24, 25], [8, 200]]]}
    top = arm_eval.merge(_record("cpu", 0.5, wall_s=400.0, compaction=comp, **kw), None, path)
    assert sorted(r["wall_s"] for r in top["runs"]) == [400.0, 900.0]
    md = arm_eval.render(top)
    assert "| 900.0 | 3.000 | one program | DDPM 30 |" in md
    assert "| 400.0 | 3.000 | compacting: 25-step segments, batch 96 -> 24 -> 8 | DDPM 30 |" in md
    assert "on the first 8 scenes of `runs/fk2plan_small` (its file holds 160 trajectories)" in md
