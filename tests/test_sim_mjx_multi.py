"""Several objects in one MJX program: padded scenes share one compilation and give C MuJoCo's verdicts per row.

Two objects (the test cylinder and a thinner one), each padded to 2 pieces of 32 vertices (one real piece + one dummy
piece), one batch mixing their grasps; the reference is C MuJoCo on each padded scene. Same cost as
``test_sim_mjx.py`` (one compilation, full protocol).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh
from _grasp_cases import CYL_RADIUS, away, cylinder_object, cylinder_with_far_piece, get_hand, make_object

from sdjax.sim import SCENEDIFFUSER, build_grasp_scene, evaluate_grasps, verdicts_from_trajectories
from sdjax.sim._common import qpos33_to_sim
from sdjax.sim._handmade import close_grasp
from sdjax.sim._padding import HullPadding


def thin_cylinder():
    m = trimesh.creation.cylinder(radius=0.022, height=0.11, sections=20)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return make_object(m, "thin_cylinder")


@pytest.mark.slow  # 2-4 min of MJX compiles on 2 CPU cores: `make test-slow`
@pytest.mark.mjx
def test_padded_objects_share_one_program_and_match_c_mujoco():
    from sdjax.sim import _mjx_backend as X

    hand, pr, pad = get_hand(), SCENEDIFFUSER, HullPadding(n_pieces=2, n_verts=32)
    objs = [cylinder_object(), thin_cylinder()]
    scenes = [build_grasp_scene(hand, o, pr, padding=pad) for o in objs]
    for s in scenes:  # 2 pieces of 32 vertices each, whatever the object
        assert [int(s.model.mesh_vertnum[i]) for i in s.obj_mesh_ids] == [32, 32]
    closed = [close_grasp(hand, objs[0], half_width=CYL_RADIUS), close_grasp(hand, objs[1], half_width=0.022)]
    qs = np.stack([closed[0], away(closed[0]), closed[1], away(closed[1])])
    idx = np.array([0, 0, 1, 1])
    ref = [evaluate_grasps(hand, None, qs[idx == k], protocol=pr, scene=scenes[k], backend="mujoco", workers=1)
           for k in range(2)]
    prog = X.program_for_scenes(scenes)
    assert len(prog.static.obj_leaves) > 0  # object leaves (mass, geom sizes, hull vertices) gathered per row
    n_compiled = len(X._COMPILED)
    q30 = np.stack([scenes[k].to_sim(qpos33_to_sim(q[None]))[0] for q, k in zip(qs, idx)])
    t = {}
    pos, pen, targets, finite = X.run_batch_mjx_multi(prog, idx, q30, timings=t)
    assert len(X._COMPILED) == n_compiled + 1  # one program for both objects
    print(f"multi-object MJX: compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s")
    assert finite.all()
    v = verdicts_from_trajectories(pos, pen, targets, finite, pr, "mjx")
    for k in range(2):
        rows = idx == k
        r = ref[k]
        assert r.success.tolist() == [True, False], f"reference verdicts changed for {objs[k].name}"
        np.testing.assert_allclose(scenes[k].from_sim(targets[rows]), r.targets, atol=1e-5)
        # shallow contact (the closed grasp) to 0.2 mm; the 3 cm deep 'away' start within 5 % (the two collision
        # routines resolve deep hull penetration differently)
        np.testing.assert_allclose(pen[rows][0], r.init_penetration[0], atol=2e-4)
        np.testing.assert_allclose(pen[rows][1], r.init_penetration[1], rtol=0.05)
        assert v.success[rows].tolist() == r.success.tolist()  # held vs released, as in C MuJoCo
        # the released object drifts under the damped push: the same ODE in both backends, to 0.1 mm
        np.testing.assert_allclose(v.displacement[rows][1], r.displacement[1], atol=1e-4)
        assert v.displacement[rows][1].max() > 0.03


def test_padding_rejects_mismatched_scenes():
    from sdjax.sim import _mjx_backend as X

    hand = get_hand()
    a = build_grasp_scene(hand, cylinder_object(), SCENEDIFFUSER, padding=HullPadding(2, 32))
    b = build_grasp_scene(hand, thin_cylinder(), SCENEDIFFUSER, padding=HullPadding(3, 32))
    with pytest.raises(ValueError, match="HullPadding"):
        X.program_for_scenes([a, b])
    c = build_grasp_scene(hand, thin_cylinder(), SCENEDIFFUSER)
    with pytest.raises(ValueError, match="HullPadding"):
        X.program_for_scenes([a, c])


def test_evaluate_grasps_multi_keeps_row_order_and_padded_geometry():
    """C backend: interleaved rows of two objects give the per-object verdicts on the same padded scenes."""
    from sdjax.sim import evaluate_grasps_multi, shared_padding

    hand, pr = get_hand(), SCENEDIFFUSER
    objs = [cylinder_object(), thin_cylinder()]
    closed = [close_grasp(hand, objs[0], half_width=CYL_RADIUS), close_grasp(hand, objs[1], half_width=0.022)]
    qs = np.stack([closed[0], closed[1], away(closed[0]), away(closed[1])])
    idx = np.array([0, 1, 0, 1])
    lines = []
    v = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1, log=lines.append)
    assert v.success.tolist() == [True, True, False, False]
    # one stage line per object, naming it, its piece count and its rows
    assert len(lines) == 2
    for line, o in zip(lines, objs):
        assert re.fullmatch(rf"object {re.escape(o.name)} \(1 pieces\): 2 grasps in \d+\.\d s", line), line
    for k in range(2):
        pad = shared_padding(objs[k])
        assert pad.n_pieces == 1 and pad.n_verts == 64
        scene = build_grasp_scene(hand, objs[k], pr, padding=pad)
        r = evaluate_grasps(hand, None, qs[idx == k], protocol=pr, scene=scene, backend="mujoco", workers=1)
        np.testing.assert_array_equal(v.success[idx == k], r.success)
        np.testing.assert_allclose(v.displacement[idx == k], r.displacement, atol=1e-12)
        np.testing.assert_allclose(v.targets[idx == k], r.targets, atol=1e-12)
    with pytest.raises(ValueError, match="obj_idx"):
        evaluate_grasps_multi(hand, objs, qs, np.array([0, 1, 2, 0]), protocol=pr, backend="mujoco")


def test_evaluate_grasps_multi_unpadded_tests_each_objects_own_pieces():
    """padded=False (C MuJoCo): the verdicts of each object's own scene (sdjax-synth --sim mujoco's geometry), which
    differ in the rollout from the padded scene's; MJX refuses it."""
    from sdjax.sim import evaluate_grasps_multi

    hand, pr = get_hand(), SCENEDIFFUSER
    objs = [cylinder_object(), thin_cylinder()]
    qs = np.stack([close_grasp(hand, objs[0], half_width=CYL_RADIUS), close_grasp(hand, objs[1], half_width=0.022)])
    idx = np.array([0, 1])
    own = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1, padded=False)
    pad = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1)
    for k in range(2):
        r = evaluate_grasps(hand, objs[k], qs[idx == k], protocol=pr, backend="mujoco", workers=1)
        np.testing.assert_array_equal(own.success[idx == k], r.success)
        np.testing.assert_allclose(own.displacement[idx == k], r.displacement, atol=1e-12)
    assert own.success.all() and pad.success.all()
    assert not np.allclose(own.displacement, pad.displacement, atol=1e-9, rtol=0)  # another geometry
    with pytest.raises(ValueError, match="padded=False"):
        evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mjx", padded=False)


def test_library_objects_of_one_bucket_have_one_program_structure():
    """Objects whose piece frames differ (MuJoCo's static ``geom_sameframe``), or whose inertial frame is or is not
    the body frame (a centred cube vs a pyramid: ``body_simple``, the mass-matrix structure), still get equal
    device-model trees."""
    import jax

    from sdjax.data.objects import get_object
    from sdjax.sim import shared_padding
    from sdjax.sim._mjx_backend import _device_model

    trees, frames = [], []
    for name in ("contactdb+cube_medium", "contactdb+cylinder_small", "contactdb+pyramid_medium"):
        o = get_object(name)
        sc = build_grasp_scene(get_hand(), o, SCENEDIFFUSER, padding=shared_padding(o))
        frames.append(sc.model.geom_sameframe.copy())
        trees.append(jax.tree_util.tree_structure(_device_model(sc, jax.devices()[0])))
        assert sc.model.body_simple[sc.obj_body] == 0
    assert not np.array_equal(frames[0], frames[1])  # what the geom fix is for
    assert trees[0] == trees[1] == trees[2]
    plain = build_grasp_scene(get_hand(), get_object("contactdb+cube_medium"), SCENEDIFFUSER)
    assert plain.model.body_simple[plain.obj_body] != 0  # what the inertial fix is for (unpadded scenes keep it)


def test_compile_side_by_side_runs_the_compiles_together_and_keeps_keys():
    """The compiles of several programs run in threads at once (a barrier only the whole set can pass), and real
    lowered JAX programs come back compiled under their keys with the right results."""
    import threading

    import jax
    import jax.numpy as jnp

    from sdjax.sim._mjx_backend import compile_side_by_side

    barrier = threading.Barrier(3, timeout=20)

    class Fake:
        def __init__(self, k):
            self.k = k

        def compile(self):
            barrier.wait()  # raises BrokenBarrierError unless all three compiles are in flight together
            return (self.k, threading.get_ident())

    out = compile_side_by_side({k: Fake(k) for k in "abc"}, threads=3)
    assert sorted(out) == ["a", "b", "c"] and [v[0] for v in (out["a"], out["b"], out["c"])] == ["a", "b", "c"]
    assert len({v[1] for v in out.values()}) == 3
    x = jax.ShapeDtypeStruct((4,), jnp.float32)
    low = {"sq": jax.jit(lambda a: a * a).lower(x), "neg": jax.jit(lambda a: -a).lower(x)}
    got = compile_side_by_side(low)
    a = jnp.arange(4.0)
    np.testing.assert_array_equal(got["sq"](a), a * a)
    np.testing.assert_array_equal(got["neg"](a), -a)
    assert compile_side_by_side({}) == {}


@pytest.mark.slow  # two MJX compiles (side by side) on 2 CPU cores: `make test-slow`
@pytest.mark.mjx
def test_evaluate_grasps_multi_mjx_compiles_every_bucket_before_running_and_matches_c_mujoco(monkeypatch):
    """Objects of two piece buckets: both programs are compiled by one ``precompile`` before any batch runs (the
    runs then find them compiled), and the MJX verdicts per row equal C MuJoCo's on the same padded scenes."""
    from sdjax.sim import _mjx_backend as X
    from sdjax.sim import evaluate_grasps_multi

    hand, pr = get_hand(), SCENEDIFFUSER
    cyl = cylinder_object()
    objs = [cyl, cylinder_with_far_piece()]
    from sdjax.sim import shared_padding
    assert [shared_padding(o).n_pieces for o in objs] == [1, 2]  # two piece buckets, two programs
    closed = close_grasp(hand, cyl, half_width=CYL_RADIUS)
    qs = np.stack([closed, away(closed), closed])
    idx = np.array([0, 0, 1])
    compiled_before_run = []
    run = X.run_batch_mjx_multi

    def spy(prog, *a, **k):
        compiled_before_run.append(len(X._COMPILED))
        return run(prog, *a, **k)

    monkeypatch.setattr(X, "run_batch_mjx_multi", spy)
    n0, t = len(X._COMPILED), {}
    lines = []
    v = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mjx", timings=t, log=lines.append)
    assert len(X._COMPILED) == n0 + 2 and compiled_before_run == [n0 + 2, n0 + 2]
    assert lines[0] == "piece buckets: 1 pieces x 2 grasps (1 objects), 2 pieces x 1 grasps (1 objects)"
    assert re.fullmatch(r"compiled the 2 bucket programs in \d+\.\d s", lines[1]), lines[1]
    assert [re.sub(r"in \d+\.\d s", "", x) for x in lines[2:]] == [
        "bucket of 1 pieces: 2 grasps ", "bucket of 2 pieces: 1 grasps "]
    assert t["compile_s"] > 0
    ref = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1)
    assert ref.success.tolist() == [True, False, True]  # the far cube changes nothing about the grasp
    np.testing.assert_array_equal(v.success, ref.success)


def _assert_early_exit_matches(ee, full):
    """``ee`` (early exit) against ``full`` (every phase): same verdicts and initial state; a passed grasp keeps
    every phase, a failed one every phase up to its first failure and nothing after it."""
    np.testing.assert_array_equal(ee.success, full.success)
    np.testing.assert_allclose(ee.init_penetration, full.init_penetration, atol=1e-12)
    np.testing.assert_allclose(ee.targets, full.targets, atol=1e-12)
    for b in range(len(full.success)):
        if full.success[b]:
            np.testing.assert_allclose(ee.displacement[b], full.displacement[b], atol=1e-12)
            continue
        first = int(np.argmin(full.direction_ok[b]))  # the first failed phase
        np.testing.assert_allclose(ee.displacement[b, :first + 1], full.displacement[b, :first + 1], atol=1e-12)
        assert np.isnan(ee.displacement[b, first + 1:]).all() and not ee.direction_ok[b, first + 1:].any()


def test_evaluate_grasps_multi_early_exit_keeps_c_mujoco_verdicts_and_skips_the_phases_after_a_failure():
    from sdjax.sim import evaluate_grasps_multi

    hand, pr = get_hand(), SCENEDIFFUSER
    objs = [cylinder_object(), thin_cylinder()]
    closed = [close_grasp(hand, objs[0], half_width=CYL_RADIUS), close_grasp(hand, objs[1], half_width=0.022)]
    qs = np.stack([closed[0], away(closed[1]), away(closed[0]), closed[1]])
    idx = np.array([0, 1, 0, 1])
    full = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1)
    ee = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1, early_exit=True)
    assert full.success.tolist() == [True, False, False, True]
    _assert_early_exit_matches(ee, full)
    # two workers: every object's grasps queued on one process pool, the same rows back in order
    lines = []
    pooled = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=2, early_exit=True,
                                   log=lines.append)
    _assert_early_exit_matches(pooled, full)
    assert [line.split(":")[0] for line in lines] == [f"object {o.name} (1 pieces)" for o in objs]


@pytest.mark.slow  # the stream programs of two piece buckets (side by side) on 2 CPU cores: `make test-slow`
@pytest.mark.mjx
def test_evaluate_grasps_multi_mjx_early_exit_streams_every_bucket_and_matches_c_mujoco():
    """MJX with ``early_exit``: each piece bucket runs the streaming test (fewer slots than grasps, so finished
    grasps hand their slot on), both buckets' stream programs compiled before any runs; per-row verdicts equal C
    MuJoCo's early-exit verdicts on the same padded scenes."""
    from sdjax.sim import _mjx_stream as S
    from sdjax.sim import evaluate_grasps_multi

    hand, pr = get_hand(), SCENEDIFFUSER
    cyl = cylinder_object()
    objs = [cyl, cylinder_with_far_piece()]
    closed = close_grasp(hand, cyl, half_width=CYL_RADIUS)
    qs = np.stack([away(closed), closed, away(closed), closed, closed])
    idx = np.array([0, 0, 0, 1, 1])
    n0, t, lines = len(S._COMPILED), {}, []
    v = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mjx", timings=t, log=lines.append,
                              early_exit=True)
    assert len(S._COMPILED) == n0 + 2  # one stream program set per bucket, 1 slot each (3 and 2 grasps)
    assert re.fullmatch(r"compiled the 2 bucket programs in \d+\.\d s", lines[1]), lines[1]
    assert re.fullmatch(r"bucket of 1 pieces: 3 grasps in \d+\.\d s, \d+ of 500 frames per grasp in 1 slots",
                        lines[2]), lines[2]
    assert t["compile_s"] > 0 and t["run_s"] > 0
    ref = evaluate_grasps_multi(hand, objs, qs, idx, protocol=pr, backend="mujoco", workers=1, early_exit=True)
    assert ref.success.tolist() == [False, True, False, True, True]
    np.testing.assert_array_equal(v.success, ref.success)
    for b in (0, 2):  # the away grasps stop at their first failed phase
        first = int(np.argmin(v.direction_ok[b]))
        assert np.isfinite(v.displacement[b, :first + 1]).all() and np.isnan(v.displacement[b, first + 1:]).all()


def test_stream_slots_gives_each_slot_about_three_grasps():
    from sdjax.sim._evaluate import stream_slots

    assert [stream_slots(n) for n in (1, 2, 3, 4, 7, 128, 384, 640)] == [1, 1, 1, 2, 4, 64, 128, 256]
    assert stream_slots(640, multiple=3) == 258 and stream_slots(5, multiple=4) == 4


def test_early_exit_with_the_warp_route_runs_whole_rollouts(monkeypatch):
    """MuJoCo Warp has no early-exit stream: with ``mjx_impl='warp'`` the batched route runs (programs faked here,
    so nothing compiles)."""
    import dataclasses
    import types

    from sdjax.sim import _mjx_backend as X
    from sdjax.sim import _mjx_stream as S
    from sdjax.sim import evaluate_grasps_multi

    hand, pr = get_hand(), dataclasses.replace(SCENEDIFFUSER, mjx_impl="warp")
    objs = [cylinder_object()]
    qs = np.stack([close_grasp(hand, objs[0], half_width=CYL_RADIUS)] * 2)
    F, calls = pr.num_frames, []
    monkeypatch.setattr(X, "program_for_scenes", lambda scenes, nd=None: types.SimpleNamespace(num_devices=1))
    monkeypatch.setattr(X, "precompile", lambda jobs, buckets=None: 0.0)

    def batched(prog, oi, q30, **kw):
        calls.append(len(q30))
        return np.zeros((len(q30), F + 1, 3)), np.zeros(len(q30)), np.zeros((len(q30), 30)), np.ones(len(q30), bool)

    def stream(*a, **k):
        raise AssertionError("the stream must not run for the warp route")

    monkeypatch.setattr(X, "run_batch_mjx_multi", batched)
    monkeypatch.setattr(S, "run_stream_mjx", stream)
    v = evaluate_grasps_multi(hand, objs, qs, np.zeros(2, int), protocol=pr, backend="mjx", early_exit=True)
    assert calls == [2] and v.success.tolist() == [True, True]  # an object that never moves passes
