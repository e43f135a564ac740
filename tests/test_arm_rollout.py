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


@pytest.mark.mjx
def test_free_space_reaches_goal_and_blocked_case_collides():
    model = franka.load_franka()
    _, mx = ar.make_mjx_model(model)
    q0 = franka.Q_READY
    goal = q0 + np.array([0.9, 0.3, 0.0, 0.4, 0.0, -0.3, 0.0], np.float32)
    # World 0: empty scene (table only). World 1: a box on the ee path (at the goal's end-effector position).
    pg, _ = franka.ee_pose(model, jnp.asarray(goal))
    blocked = _scene_with(tt.BOX, np.asarray(pg), np.array([0.05, 0.05, 0.05]))
    scenes = [_scene_with(None, None, None), blocked]
    geoms = {k: jnp.asarray(v) for k, v in tt.stack_scene_arrays(scenes).items()}
    plan = ar.straight_line_planner()
    Q0 = jnp.asarray(np.stack([q0, q0]))
    G = jnp.asarray(np.stack([goal, goal]))
    res = ar.rollout(mx, model, plan, None, Q0, G, geoms, jax.random.PRNGKey(0), max_steps=300)
    res = jax.tree.map(np.asarray, res)
    assert res["success"].tolist() == [True, True]
    assert res["collided"].tolist() == [False, True]
    assert res["min_clearance"][0] > 0 and res["min_clearance"][1] < 0
    assert 1 < res["steps"][0] < 300
    # Collision attribution: world 0 never touched; world 1's straight-line plan itself runs into the box.
    assert res["first_collision_step"][0] == -1 and res["first_collision_step"][1] >= 1
    assert np.isinf(res["plan_clearance_at_collision"][0]) and res["plan_clearance_at_collision"][1] < 0
    # Same protocol in C MuJoCo: same arrival step and final state.
    steps_c, q_c = _c_mujoco_rollout(model, q0.astype(np.float64), goal.astype(np.float64), 300, plan)
    assert abs(int(res["steps"][0]) - steps_c) <= 1
    np.testing.assert_allclose(res["q"][0], q_c, atol=2e-2)
    s = ar.summarize(res)
    assert s["success"] == 1.0 and s["collision_rate"] == 0.5
    assert s["collisions"]["collided"] == 1 and s["collisions"]["plan"] == 1 and s["collisions"]["execution"] == 0
