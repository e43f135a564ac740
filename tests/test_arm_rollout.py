"""MJX closed-loop arm execution: free-space case reaches its goal; a blocked case counts a collision."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sdjax.data import tabletop as tt
from sdjax.robots import franka
from sdjax.sim import arm_rollout as ar


def _scene_with(kind, pos, size):
    K = 8
    k = np.full(K, tt.EMPTY, np.int32)
    p = np.zeros((K, 3))
    p[:, 2] = -10
    s = np.zeros((K, 3))
    if kind is not None:
        k[0], p[0], s[0] = kind, pos, size
    return tt.TabletopScene(k, p, s, np.zeros(K), 0)


def _c_mujoco_rollout(model, q0, goal, max_steps, plan_fn):
    """The same protocol in C MuJoCo, one world (reference for the MJX loop)."""
    m, _ = ar.make_mjx_model(model)
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    d.ctrl[:] = q0
    mujoco.mj_forward(m, d)
    target = q0.copy()
    for j in range(max_steps):
        plan = np.asarray(plan_fn(None, franka.normalize_joints(d.qpos[None].astype(np.float32)),
                                  franka.normalize_joints(goal[None]), None))
        new = np.clip(franka.denormalize_joints(plan[0, 10]), model.lower, model.upper)
        for s in range(3):
            d.ctrl[:] = target if s == 0 else new
            mujoco.mj_step(m, d)
        target = new
        if np.linalg.norm(d.qpos - goal) < 0.2:
            return j + 1, d.qpos.copy()
    return max_steps, d.qpos.copy()


@pytest.fixture(scope="module")
def eight_worlds():
    """8 worlds that finish at different steps under a straight-line planner, and their one-program rollout.

    Worlds 0-4: empty scenes (table only), goals at 0.25 .. 1.4 x d from the ready pose; 5: already at its goal;
    6: out of reach (a goal beyond joint 1's limit: the clipped PD target never gets within 0.2 rad);
    7: the 1.0 x d goal with a box at the goal's end-effector position, on the path."""
    model = franka.load_franka()
    _, mx = ar.make_mjx_model(model)
    q0 = np.asarray(franka.Q_READY, np.float32)
    d = np.array([0.9, 0.3, 0.0, 0.4, 0.0, -0.3, 0.0], np.float32)
    pg, _ = franka.ee_pose(model, jnp.asarray(q0 + d))
    blocked = _scene_with(tt.BOX, np.asarray(pg), np.array([0.05, 0.05, 0.05]))
    goals = np.stack([q0 + s * d for s in [0.25, 0.4, 0.6, 1.0, 1.4, 0.0, 1.0, 1.0]])
    goals[6, 0] = model.upper[0] + 0.5
    scenes = [_scene_with(None, None, None)] * 7 + [blocked]
    geoms = {k: jnp.asarray(v) for k, v in tt.stack_scene_arrays(scenes).items()}
    plan = ar.straight_line_planner(speed=4.0)
    args = (jnp.asarray(np.tile(q0, (8, 1))), jnp.asarray(goals), geoms, jax.random.PRNGKey(0))
    ref = jax.tree.map(np.asarray, ar.rollout(mx, model, plan, None, *args, max_steps=80))
    return dict(model=model, mx=mx, plan=plan, args=args, ref=ref, q0=q0, goals=goals)


@pytest.mark.mjx
def test_free_space_reaches_goal_and_blocked_case_collides(eight_worlds):
    w = eight_worlds
    res, model = w["ref"], w["model"]
    assert res["success"].tolist() == [True] * 6 + [False, True]
    assert res["collided"].tolist() == [False] * 7 + [True]
    assert (res["min_clearance"][:7] > 0).all() and res["min_clearance"][7] < 0
    assert res["steps"][5] == 0 and res["steps"][6] == 80 and (res["steps"][:5] > 1).all()
    assert (np.diff(res["steps"][:5]) > 0).all()  # farther goals take longer
    # Collision attribution: world 0 never touched; world 7's straight-line plan itself runs into the box.
    assert res["first_collision_step"][0] == -1 and res["first_collision_step"][7] >= 1
    assert np.isinf(res["plan_clearance_at_collision"][0]) and res["plan_clearance_at_collision"][7] < 0
    # Same protocol in C MuJoCo: same arrival step and final state (worlds 3 and 6).
    for i in (3, 6):
        steps_c, q_c = _c_mujoco_rollout(model, w["q0"].astype(np.float64), w["goals"][i].astype(np.float64), 80,
                                         w["plan"])
        assert abs(int(res["steps"][i]) - steps_c) <= 1
        np.testing.assert_allclose(res["q"][i], q_c, atol=2e-2)
    s = ar.summarize(res, 80)
    assert s["success"] == 0.875 and s["collision_rate"] == 0.125
    assert s["collisions"]["collided"] == 1 and s["collisions"]["plan"] == 1 and s["collisions"]["execution"] == 0


@pytest.mark.mjx
@pytest.mark.parametrize("precompile", [False, True], ids=["lazy", "precompile"])
def test_compacting_rollout_matches_the_plain_loop(eight_worlds, precompile):
    """Dropping finished worlds between segments changes nothing for a deterministic planner: same arrival
    steps, collisions, clearances and final states as the one-program loop, in the caller's order."""
    w = eight_worlds
    ref, plan = w["ref"], w["plan"]
    pf = lambda state, x, g, k: plan(None, x, g, k)  # noqa: E731
    timings = {}
    got = ar.rollout_compacting(w["mx"], w["model"], pf, None, None, *w["args"], max_steps=80, segment=10,
                                factor=4, min_batch=2, precompile=precompile, timings=timings)
    assert ar.bucket_sizes(8, 4, 2) == [8, 2] and ar.bucket_sizes(2560, 4, 64) == [2560, 640, 160, 64]
    assert ar.bucket_sizes(8, 2, 2) == [8, 4, 2] and ar.bucket_sizes(8, 1, 2) == [8]
    # the batch shrank to 2 rows once only the slowest and the unreachable world were left
    assert [s for s, _ in timings["sizes"]] == [8, 2], (timings["sizes"], ref["steps"])
    assert sum(n for _, n in timings["sizes"]) == 80
    # each size's segment program compiled once (ahead or when the batch shrank), and the loop used it
    assert timings["compiles"] == {"init": 1, "advance": 2, "finish": 2}, timings["compiles"]
    assert len(set(ref["steps"].tolist())) >= 6  # the worlds really finish apart
    for k in ("success", "steps", "collided", "first_collision_step"):
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    for k in ("min_clearance", "final_dist", "q", "plan_clearance_at_collision"):
        np.testing.assert_allclose(got[k], ref[k], atol=1e-5, err_msg=k)
    assert int(got["n_steps"]) == int(ref["n_steps"]) == 80
