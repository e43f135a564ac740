"""Early exit of the grasp test (C MuJoCo): stopping at the first failed load phase keeps every verdict."""

import numpy as np

from sdjax.data import grasp_dataset as gd
from sdjax.data.objects import get_object
from sdjax.robots import load_hand
from sdjax.sim import evaluate_grasps
from sdjax.sim._mujoco_backend import run_one
from sdjax.sim._scene import build_grasp_scene


def test_early_exit_keeps_verdicts_and_skips_frames():
    ds = gd.load_grasp_dataset("assets/grasps_small/grasps.npz")
    name = "contactdb+cube_small"
    rows = np.where(ds.object_name == name)[0]
    ok, bad = rows[ds.success_scenediffuser[rows]][:3], rows[~ds.success_scenediffuser[rows]][:5]
    q = ds.qpos[np.concatenate([ok, bad])]
    hand, obj = load_hand("shadowhand"), get_object(name)
    full = evaluate_grasps(hand, obj, q, workers=2)
    fast = evaluate_grasps(hand, obj, q, workers=2, early_exit=True)
    assert full.success[:3].all() and not full.success[3:].any()  # the shipped verdicts, recomputed
    np.testing.assert_array_equal(fast.success, full.success)
    np.testing.assert_array_equal(fast.init_penetration, full.init_penetration)
    # phases run agree exactly; the first failed phase is the last one run, later ones are NaN / not ok
    ran = np.isfinite(fast.displacement)
    np.testing.assert_allclose(fast.displacement[ran], full.displacement[ran], rtol=0, atol=0)
    for b in range(len(q)):
        k = int(np.argmin(full.direction_ok[b])) if not full.success[b] else 6
        assert ran[b, :min(k + 1, 6)].all() and not ran[b, k + 1:].any()
    assert not fast.direction_ok[~ran].any() and np.all(fast.finite == full.finite)
    # frames: a pass runs all 500, a failure stops at the end of its failed phase
    scene = build_grasp_scene(hand, obj, "scenediffuser")
    from sdjax.sim._common import qpos33_to_sim

    q30 = scene.to_sim(qpos33_to_sim(q[[0, 3]]))
    r_ok, r_bad = run_one(scene, q30[0], early_exit=True), run_one(scene, q30[1], early_exit=True)
    k = int(np.argmin(full.direction_ok[3]))
    assert r_ok["frames_run"] == 500 and r_bad["frames_run"] == 200 + 50 * (k + 1)
