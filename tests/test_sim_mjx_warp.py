"""MJX's Warp implementation (``GraspProtocol(mjx_impl="warp")``) against C MuJoCo on the hand-made grasp cases.

MuJoCo Warp collides with C MuJoCo's routines, so its trajectories follow C MuJoCo's closely (float32 against
float64), where MJX's JAX implementation differs by up to ~1 cm on held grasps (``test_sim_mjx.py``). A shortened
protocol (60 settle frames, 6 x 40 load frames: drifts of released objects still pass 2 cm) keeps the CPU run to
about a minute (the Warp kernels compile once per machine, cached on disk).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest
from _grasp_cases import away, close_grasp, cylinder_object, four_cases, get_hand

from sdjax.sim import SCENEDIFFUSER, GraspProtocol, agreement_rate, build_grasp_scene, evaluate_grasps

pytest.importorskip("warp", reason="warp-lang is part of the dev install (pip install -e '.[warp]')")

SHORT = dataclasses.replace(SCENEDIFFUSER, settle_frames=60, phase_frames=40, mjx_impl="warp")


@pytest.mark.mjx
def test_warp_rollouts_follow_c_mujoco_on_hand_made_cases():
    hand, obj = get_hand(), cylinder_object()
    qs = four_cases(close_grasp(hand, obj))  # closed, opened, away, lifted 12 mm
    scene = build_grasp_scene(hand, obj, SHORT)
    vc = evaluate_grasps(hand, obj, qs, protocol=SHORT, scene=scene, backend="mujoco", workers=1)
    timings = {}
    vw = evaluate_grasps(hand, obj, qs, protocol=SHORT, scene=scene, backend="mjx", timings=timings)
    print(f"Warp compile {timings['compile_s']:.1f} s, run {timings['run_s']:.1f} s; C {vc.success} "
          f"Warp {vw.success}; max |disp diff| {np.abs(vw.displacement - vc.displacement).max(1)} m")
    assert vc.success[:3].tolist() == [True, False, False], "reference verdicts changed (closed, opened, away)"
    assert agreement_rate(vc, vw) == 1.0
    assert vw.finite.all()
    np.testing.assert_allclose(vw.targets, vc.targets, atol=1e-5)
    np.testing.assert_allclose(vw.init_penetration, vc.init_penetration, atol=2e-4)
    # held and released alike, every phase's displacement follows C MuJoCo's to 1 mm (the JAX implementation's held
    # trajectories differ by up to ~1 cm)
    np.testing.assert_allclose(vw.displacement, vc.displacement, atol=1e-4)
    assert np.all(vw.displacement[1:3].max(axis=1) > SHORT.max_displacement)  # released: the objects drift off


@pytest.mark.mjx
def test_warp_contact_overflow_is_an_error_naming_the_field():
    from sdjax.sim import _mjx_warp
    from sdjax.sim import _mujoco_backend as mb
    from sdjax.sim._common import qpos33_to_sim
    from sdjax.sim._mjx_backend import program_for

    hand, obj = get_hand(), cylinder_object()
    pr = dataclasses.replace(SHORT, settle_frames=2, phase_frames=1, mjx_warp_contacts=1)
    scene = build_grasp_scene(hand, obj, pr)
    d = mb.initial_state(scene, scene.to_sim(qpos33_to_sim(close_grasp(hand, obj)[None]))[0])
    assert d.ncon > 1, "the closed grasp touches in several places"
    prog = program_for(scene)
    o = jax.tree_util.tree_map(lambda a: a[0], prog.objs)
    with pytest.raises(RuntimeError, match="mjx_warp_contacts"):
        _mjx_warp.rollout(scene, np.repeat(d.qpos[None], 4, 0), np.repeat(d.ctrl[None], 4, 0), 1, o, prog.static)


def test_mjx_impl_is_validated():
    with pytest.raises(ValueError, match="mjx_impl"):
        GraspProtocol(mjx_impl="cuda")
    with pytest.raises(ValueError, match="mjx_warp_contacts"):
        GraspProtocol(mjx_warp_contacts=0)


def test_bench_merge_keeps_the_jax_headline_beside_warp_rows(tmp_path):
    from bench_grasp_eval import merge_results

    p = tmp_path / "b.json"
    jax_row = dict(machine="h100", backend="mjx", protocol="scenediffuser", batch=1024, ls_iterations=4,
                   grasp_tests_per_s=24.4)  # a row from before mjx_impl existed
    merge_results(p, [jax_row], dict(backend_agreement=0.891, agreement_set_size=64,
                                     backend_agreement_by_protocol={"scenediffuser": {"agreement": 0.891, "n": 64}}))
    warp_row = dict(jax_row, mjx_impl="warp", grasp_tests_per_s=300.0)
    out = merge_results(p, [warp_row, dict(jax_row, mjx_impl="jax", grasp_tests_per_s=25.0)],
                        dict(backend_agreement=None, agreement_set_size=64,
                             backend_agreement_by_protocol={"scenediffuser+warp": {"agreement": 1.0, "n": 64}}))
    assert out["backend_agreement"] == 0.891  # the warp entry never replaces the JAX implementation's headline
    assert set(out["backend_agreement_by_protocol"]) == {"scenediffuser", "scenediffuser+warp"}
    rates = sorted(r["grasp_tests_per_s"] for r in out["runs"])
    assert rates == [25.0, 300.0]  # the old JAX row (no mjx_impl) was replaced by the new JAX row, warp kept apart


@pytest.mark.mjx
def test_warp_rows_of_several_objects_keep_their_order():
    """``evaluate_grasps_multi`` with two padded objects of one bucket, rows interleaved: each row is simulated with
    its own object's Warp model (rows are grouped by object and put back in order)."""
    import trimesh
    from _grasp_cases import make_object

    from sdjax.sim import evaluate_grasps_multi

    hand, cyl = get_hand(), cylinder_object()
    box = make_object(trimesh.creation.box(extents=(0.12, 0.05, 0.05)), "box")
    closed = close_grasp(hand, cyl)
    qs = np.stack([closed, closed, away(closed), away(closed)])
    idx = np.array([0, 1, 0, 1])
    pr = dataclasses.replace(SHORT, settle_frames=20, phase_frames=2)
    vc = evaluate_grasps_multi(hand, [cyl, box], qs, idx, protocol=pr, backend="mujoco", workers=1)
    vw = evaluate_grasps_multi(hand, [cyl, box], qs, idx, protocol=pr, backend="mjx")
    np.testing.assert_allclose(vw.init_penetration, vc.init_penetration, atol=2e-4)
    np.testing.assert_allclose(vw.targets, vc.targets, atol=1e-5)
    # held rows to 1e-5 m; the released rows' objects fly off fast, and agree to 0.5 %
    np.testing.assert_allclose(vw.settle_displacement, vc.settle_displacement, rtol=5e-3, atol=1e-4)
    assert abs(vc.settle_displacement[1] - vc.settle_displacement[0]) > 1e-3, "the two objects move differently"
