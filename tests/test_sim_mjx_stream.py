"""Early-exit streaming MJX grasp test (``sdjax.sim._mjx_stream``): the batched test's verdicts, fewer frames.

One padded cylinder scene, 12 hand-made grasps (closed, opened, away, lifted, 8 perturbed closed ones) and a
shortened protocol (settle 30 frames, push phases of 15 frames, threshold 8.5 mm): two compilations (batched,
stream; about 55 s each on the 2-core CPU) and three runs of about 20 s, about 3 min in all. At 15-frame phases a free object drifts about 8.2 mm in the first push (from rest) and 8.8 mm in the
+y / +z pushes (which start from the previous phase's velocity), so released objects fail in phase 0 or 2, and held
ones fail at different phases or pass: the set mixes passes with failures at phases 0, 2 and 4.

Two references. ``run_stream_mjx(..., early_exit=False)`` runs every grasp through the whole protocol in the same
compiled programs: the early-exit run must equal it bit for bit (8 slots for 12 grasps, so slots are refilled and a
grasp's neighbours and their phases differ between the two runs). ``run_batch_mjx_multi`` +
``verdicts_from_trajectories`` (chunks of 8) is another XLA program, whose last-bit rounding contact amplifies to mm
on held grasps (as between its own bucket sizes, see ``sdjax.sim._mjx_stream``): it must give the same verdicts on
the four hand-made grasps (at most one of the perturbed ones may flip), the same init (penetration, squeeze targets)
and the same drift of the released objects.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from _grasp_cases import away, close_grasp, cylinder_object, cylinder_with_far_piece, get_hand, opened

from sdjax.sim import SCENEDIFFUSER, HullPadding, build_grasp_scene, verdicts_from_trajectories
from sdjax.sim._common import qpos33_to_sim
from sdjax.sim._handmade import perturb_grasps

SLOTS = 8


@pytest.mark.slow  # 2-4 min of MJX compiles on 2 CPU cores: `make test-slow`
@pytest.mark.mjx
def test_stream_gives_the_batched_verdicts_and_stops_failures_early():
    from sdjax.sim._mjx_backend import program_for_scenes, run_batch_mjx_multi
    from sdjax.sim._mjx_stream import run_stream_mjx

    hand, obj = get_hand(), cylinder_object()
    closed = close_grasp(hand, obj)
    lifted = closed.copy()
    lifted[:3] += np.array([0.0, 0.0, 0.012])
    qs = np.concatenate([np.stack([closed, opened(closed), away(closed), lifted]),
                         perturb_grasps(closed[None], 12, 1, levels=(0.5, 1.0, 2.0, 3.0))[:8]])
    pr = dataclasses.replace(SCENEDIFFUSER, settle_frames=30, phase_frames=15, max_displacement=0.0085)
    scene = build_grasp_scene(hand, obj, pr, padding=HullPadding(n_pieces=1, n_verts=32))
    prog = program_for_scenes([scene])
    q30 = scene.to_sim(qpos33_to_sim(qs))
    idx = np.zeros(len(qs), np.int64)

    for kw, match in [(dict(slots=SLOTS, block_frames=4), "block_frames=4 must divide"),
                      (dict(slots=0), "slots"), (dict(slots=SLOTS, obj_idx=idx[:3]), "obj_idx")]:
        with pytest.raises(ValueError, match=match):
            run_stream_mjx(prog, kw.pop("obj_idx", idx), q30, **kw)
    odd = build_grasp_scene(hand, obj, dataclasses.replace(pr, settle_frames=20), padding=scene.padding)
    with pytest.raises(ValueError, match=r"pass block_frames=5 \(their gcd\)"):  # 20 vs 15 frames
        run_stream_mjx(program_for_scenes([odd]), idx, q30, slots=SLOTS)

    t_ref, t_full, t = {}, {}, {}
    t0 = time.perf_counter()
    pos, pen, targets, finite = run_batch_mjx_multi(prog, idx, q30, buckets=(SLOTS,), timings=t_ref)
    ref = verdicts_from_trajectories(pos, pen, targets, finite, pr, "mjx")
    t1 = time.perf_counter()
    full = run_stream_mjx(prog, idx, q30, slots=SLOTS, early_exit=False, timings=t_full)
    t2 = time.perf_counter()
    r = run_stream_mjx(prog, idx, q30, slots=SLOTS, timings=t)
    t3 = time.perf_counter()
    F = pr.num_frames
    print(f"\nbatched: {t1 - t0:.1f} s (compile {t_ref['compile_s']:.1f}, run {t_ref['run_s']:.1f}); streamed, no early "
          f"exit: {t2 - t1:.1f} s (compile {t_full['compile_s']:.1f}, run {t_full['run_s']:.1f}, {t_full['blocks']} blocks); "
          f"streamed: {t3 - t2:.1f} s (run {t['run_s']:.1f}, init {t['init_s']:.2f}, {t['blocks']} blocks, "
          f"{t['inits']} inits); grasp frames {t['grasp_frames']} of {len(qs) * F} "
          f"({t['grasp_frames'] / (len(qs) * F):.2f}), slot frames {t['slot_frames']} vs {t_full['slot_frames']}; "
          f"frames_run {r['frames_run'].tolist()}; success {ref.success.astype(int).tolist()}")

    # the set can fail the test: passes, and failures in the first and in later phases
    assert np.isfinite(full["displacement"]).all() and (full["frames_run"] == F).all() and full["finite"].all()
    first_fail = np.where(full["direction_ok"].all(1), -1, np.argmin(full["direction_ok"], axis=1))
    assert full["success"].any() and (first_fail == 0).any() and (first_fail > 0).any()

    # early exit vs the whole protocol in the same programs (other slot neighbours): identical, bit for bit
    np.testing.assert_array_equal(r["success"], full["success"])
    ran = np.isfinite(r["displacement"])
    expect_ran = np.arange(6)[None] <= np.where(first_fail < 0, 5, first_fail)[:, None]  # up to the first failure
    np.testing.assert_array_equal(ran, expect_ran)
    np.testing.assert_array_equal(r["displacement"][ran], full["displacement"][ran])
    np.testing.assert_array_equal(r["direction_ok"][ran], full["direction_ok"][ran])
    assert not r["direction_ok"][~ran].any()
    for k in ("init_penetration", "targets", "settle_displacement", "finite"):
        np.testing.assert_array_equal(r[k], full[k], err_msg=k)

    # vs the batched test: the same init; free objects (opened, away) the same drift and verdict. Held grasps differ in
    # the last bits between XLA programs, amplified by contact (see the module docstring): their displacements differ
    # by mm (measured 2026-12-20: 5.2 mm batched against 9.9 mm streamed on one perturbed grasp), so a grasp near
    # the 8.5 mm threshold may flip; at most one of the 12 verdicts may differ
    assert (r["success"] != ref.success).sum() <= 1
    np.testing.assert_array_equal(r["success"][:4], ref.success[:4])  # closed, opened, away, lifted
    np.testing.assert_allclose(r["init_penetration"], ref.init_penetration, rtol=0, atol=1e-7)
    np.testing.assert_allclose(r["targets"], ref.targets, rtol=0, atol=1e-6)
    assert not ref.success[1:3].any()
    np.testing.assert_allclose(full["displacement"][1:3], ref.displacement[1:3], rtol=0, atol=1e-6)

    # frames: a grasp stops at the end of its first failed phase; passes run the whole protocol
    expect_frames = np.where(full["success"], F, pr.settle_frames + pr.phase_frames * (first_fail + 1))
    np.testing.assert_array_equal(r["frames_run"], expect_frames)
    assert np.all(r["frames_run"][~r["success"]] < F)
    assert t["grasp_frames"] == r["frames_run"].sum() < len(qs) * F
    assert t["slot_frames"] == t["blocks"] * SLOTS * pr.phase_frames < t_full["slot_frames"]
    assert t["inits"] >= 2  # refilled at least once


@pytest.mark.slow  # two stream compiles (side by side) on 2 CPU cores: `make test-slow`
@pytest.mark.mjx
def test_precompile_stream_compiles_every_bucket_and_the_runs_find_them_ready():
    """Two piece buckets (the cylinder, and the cylinder with a second, far piece): ``precompile_stream`` compiles
    both stream programs; the runs then compile nothing and give C MuJoCo's verdicts (held / released) per object."""
    from sdjax.sim import evaluate_grasps
    from sdjax.sim._mjx_backend import program_for_scenes
    from sdjax.sim._mjx_stream import _COMPILED, precompile_stream, run_stream_mjx

    hand, cyl, two = get_hand(), cylinder_object(), cylinder_with_far_piece()
    pr = dataclasses.replace(SCENEDIFFUSER, settle_frames=30, phase_frames=15, max_displacement=0.0085)
    scenes = [build_grasp_scene(hand, o, pr, padding=HullPadding(n_pieces=k, n_verts=32))
              for o, k in ((cyl, 1), (two, 2))]
    progs = [program_for_scenes([s]) for s in scenes]
    n0 = len(_COMPILED)
    assert precompile_stream(progs, SLOTS) > 0
    assert len(_COMPILED) == n0 + 2
    assert precompile_stream(progs, SLOTS) < 1.0 and len(_COMPILED) == n0 + 2  # nothing left to compile
    closed = close_grasp(hand, cyl)
    qs = np.stack([closed, away(closed)])
    for s, prog in zip(scenes, progs):
        t = {}
        r = run_stream_mjx(prog, np.zeros(2, np.int64), s.to_sim(qpos33_to_sim(qs)), slots=SLOTS, timings=t)
        assert t["compile_s"] < 1.0
        ref = evaluate_grasps(hand, None, qs, protocol=pr, scene=s, backend="mujoco", workers=1)
        assert ref.success.tolist() == [True, False]
        assert r["success"].tolist() == ref.success.tolist()
