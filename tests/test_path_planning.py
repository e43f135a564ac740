"""Training batches, episodes, A*, metrics and the jitted diffusion planner (stand-in network) end to end."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from sdjax import diffusion
from sdjax.data import navgraph
from sdjax.tasks.path import astar, dataset, episodes, metrics, planner
from sdjax.tasks.path import representation as rep
from sdjax.tasks.path.train_data import PathTrainData

CFG = dataset.SynthConfig(n_scenes=2, n_test=1, n_points=8192)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return dataset.build(CFG, tmp_path_factory.mktemp("paths"))


def test_build_cache_and_split(data_dir):
    meta = dataset.load_meta(data_dir)
    assert meta["train"] == ["scene0000_00"] and meta["test"] == ["scene0600_00"]
    assert dataset.build(CFG, data_dir.parent) == data_dir  # cached: same folder, no rebuild
    tr = dataset.load_split(data_dir, "train")
    assert len(tr) == 1 and len(tr[0].paths) == meta["scenes"][0]["paths"] > 0
    s = tr[0]
    lo, hi = s.points[:, :2].min(0), s.points[:, :2].max(0)
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-5)  # centred
    assert abs(np.percentile(s.points[:, 2], 1)) < 1e-5


def test_parallel_build_writes_the_same_files(data_dir, tmp_path):
    """Scenes are seeded by index: a 2-process build writes byte-identical scene, height and path files."""
    par = dataset.build(CFG, tmp_path, workers=2)
    files = sorted(q.relative_to(data_dir) for q in data_dir.rglob("*") if q.is_file() and q.name != "meta.json")
    assert files and files == sorted(q.relative_to(par) for q in par.rglob("*") if q.is_file() and q.name != "meta.json")
    for f in files:
        assert (data_dir / f).read_bytes() == (par / f).read_bytes(), f
    assert dataset.load_meta(par)["scenes"] == dataset.load_meta(data_dir)["scenes"]


def test_train_batch_is_a_rotated_dataset_window(data_dir):
    scenes = dataset.load_split(data_dir, "train")
    td = PathTrainData(scenes, n_points=2048)
    b = td.batch(np.random.default_rng(0), 4)
    assert b["x"].shape == (4, 32, 2) and b["points"].shape == (4, 2048, 6)
    assert np.abs(b["x"][:, 1:]).max() <= 1.0 + 1e-5  # normalised deltas (steps <= 0.08 m)
    assert b["obs_mask"][:, 0].all() and not b["obs_mask"][:, 1:].any()
    np.testing.assert_array_equal(b["obs_values"][:, 0], b["x"][:, 0])
    assert 0.0 <= b["points"][..., 3:].min() and b["points"][..., 3:].max() <= 1.0
    # undo the rotation: the decoded window equals a window of some train path
    td0 = PathTrainData(scenes, n_points=2048, rotate=False)
    b0 = td0.batch(np.random.default_rng(1), 2)
    pos = np.asarray(rep.decode(b0["x"]))
    paths = [p for _, p in scenes[0].paths]
    for w in pos:
        assert any(len(p) >= 32 and np.any([np.allclose(p[s:s + 32], w, atol=1e-4) for s in range(len(p) - 31)])
                   for p in paths)


def test_astar_hand_made_grid():
    free = np.ones((5, 7), bool)
    free[0:4, 3] = False  # a wall with a gap at the bottom row
    path = astar.astar(free, (0, 0), (0, 6))
    assert path[0] == (0, 0) and path[-1] == (0, 6)
    assert all(free[c] for c in path) and (4, 3) in path
    free[4, 3] = False
    assert astar.astar(free, (0, 0), (0, 6)) is None


def test_astar_plan_open_room():
    cl = navgraph.clearance(np.array([[50.0, 50.0]]), (-1.0, 3.0, -1.0, 1.0))
    r = astar.plan(cl, np.array([0.0, 0.0]), np.array([2.4, 0.0]))
    assert r["success"] and r["steps"] == 29 and r["length"] == pytest.approx(2.4, abs=0.05)


def test_metrics_closed_form():
    m = metrics.summarize(success=[True, False, True], steps=[30, 150, 60], length=[2.0, 5.0, 3.0],
                          n_invalid=[0, 10, 2], n_steps_run=[30, 150, 60], shortest_length=[2.0, 4.0, 2.0])
    assert m["success"] == pytest.approx(2 / 3) and m["avg_steps"] == pytest.approx(80.0)
    assert m["collision_rate"] == pytest.approx(12 / 240) and m["path_length_ratio"] == pytest.approx(1.25)


class _Stub(nnx.Module):
    """Stand-in network: eps whose x0 prediction is 'full speed +x'; condition = mean point (exercises encoding)."""

    def __init__(self, sched):
        self.abar = nnx.Variable(sched.alphas_cumprod)
        self.n_cond = nnx.Variable(jnp.zeros(()))

    def condition(self, points):
        return jnp.mean(points, axis=1, keepdims=True)

    def __call__(self, x_t, t, context):
        a = self.abar[...][t][:, None, None]
        target = jnp.zeros(x_t.shape[1:]).at[:, 0].set(1.0)
        return (x_t - jnp.sqrt(a) * target) / jnp.sqrt(1.0 - a) + 0.0 * context[:, :1, :1]


def test_planner_end_to_end_with_stub(data_dir):
    scenes = dataset.load_split(data_dir, "test")
    ep = episodes.make_episodes(scenes, n_points=4096, max_episodes=3)
    assert len(ep) == 3 and ep.points.shape == (1, 4096, 6)
    sched = diffusion.make_schedule("linear", 4)
    pc = planner.PlanConfig(batch_size=2, max_steps=12, goal_scale=0.2, collision_scale=1.0)
    res, wall, first = planner.run_episodes(_Stub(sched), sched, ep, pc)
    assert res["success"].shape == (3,) and res["traj"].shape == (3, 13, 2)
    steps = np.linalg.norm(np.diff(res["traj"], axis=1), axis=-1)
    assert steps.max() <= 0.08 + 1e-5
    # the executed trajectory never enters an in-band obstacle of the episode cloud
    from sdjax.data import indoor_scenes

    band = indoor_scenes.band_points(ep.points[0, :, :3], ep.heights[0])
    d = np.sqrt(((res["traj"].reshape(-1, 2)[:, None] - band[None, :, :2]) ** 2).sum(-1)).min()
    assert d >= 0.08 - 1e-6
    m = metrics.summarize(res["success"], res["steps"], res["length"], res["n_invalid"], res["n_steps_run"],
                          ep.shortest[:3], pc.max_steps)
    assert m["episodes"] == 3 and 0.0 <= m["collision_rate"] <= 1.0
    a = episodes.astar_baseline(ep)
    assert a["astar_success"] == 1.0  # dataset paths exist, so the grid has a path of <= 120 steps


def test_guide_steps_reach_both_guides():
    """--guide-steps k makes both planner guides (collision A9, goal) take k gradient steps per denoising step."""
    assert [g.inner_steps for g in planner.make_guides(planner.PlanConfig())] == [1, 1]
    gs = planner.make_guides(planner.PlanConfig(guide_steps=3, objective="all_frame_l1"))
    assert [g.inner_steps for g in gs] == [3, 3] and [g.scale for g in gs] == [1.0, 0.2]
