"""MJX backend vs C MuJoCo: the same verdicts (and nearly the same trajectories) on hand-made grasp cases.

One compiled model (the ``scenediffuser`` protocol around the test cylinder), one batch of 4 grasps (one bucket),
the full protocol (500 frames x 10 substeps). On the shared 2-core machine MJX spends about 1 CPU-minute compiling
(1.5-2.5 min wall under load) and about 18 s running; a shortened protocol would not save much, and it cannot keep the
verdicts (a free object drifts past 2 cm only in phases of >= ~36 frames), so none is used.
"""

from __future__ import annotations

import numpy as np
import pytest
from _grasp_cases import close_grasp, cylinder_object, four_cases, get_hand

from sdjax.sim import SCENEDIFFUSER, agreement_rate, build_grasp_scene, evaluate_grasps


@pytest.mark.mjx
def test_mjx_matches_c_mujoco_on_hand_made_cases():
    hand, obj = get_hand(), cylinder_object()
    qs = four_cases(close_grasp(hand, obj))  # closed, opened, away, lifted 12 mm
    pr = SCENEDIFFUSER
    scene = build_grasp_scene(hand, obj, pr)
    vc = evaluate_grasps(hand, obj, qs, protocol=pr, scene=scene, backend="mujoco", workers=1)
    timings = {}
    vm = evaluate_grasps(hand, obj, qs, protocol=pr, scene=scene, backend="mjx", timings=timings)
    print(f"MJX compile {timings['compile_s']:.1f} s, run {timings['run_s']:.1f} s; C verdicts {vc.success}, "
          f"MJX verdicts {vm.success}, max displacement C {vc.displacement.max(1)}, MJX {vm.displacement.max(1)}")
    assert vc.success[:3].tolist() == [True, False, False], "reference verdicts changed (closed, opened, away)"
    assert vm.success.tolist() == vc.success.tolist()
    assert agreement_rate(vc, vm) == 1.0
    assert vm.finite.all() and vc.finite.all()
    # the squeeze (same n.J rule, float32 vs float64) gives the same PD targets
    np.testing.assert_allclose(vm.targets, vc.targets, atol=1e-5)
    np.testing.assert_allclose(vm.init_penetration, vc.init_penetration, atol=2e-4)
    # held grasps: both below the threshold (contact sets differ between MJX's and C MuJoCo's collision routines,
    # so held trajectories differ by up to ~1 cm; measured 2 - 9 mm here)
    assert np.all(vm.displacement[vc.success] < 0.015)
    # released objects (opened, away) drift freely under the damped push: the same ODE in both, to 0.1 mm
    np.testing.assert_allclose(vm.displacement[1:3], vc.displacement[1:3], atol=1e-4)
    assert np.all(vm.displacement[1:3].max(axis=1) > 0.03)


@pytest.mark.slow  # 2-4 min of MJX compiles on 2 CPU cores: `make test-slow`
@pytest.mark.mjx
def test_mjx_strict_protocol_runs_in_float64_and_holds_what_c_mujoco_holds():
    """``strict`` has no object damping; float32 MJX went non-finite on these grasps, float64 MJX holds them."""
    from bench_grasp_eval import grasp_set, make_object

    from sdjax.sim import STRICT

    assert STRICT.mjx_float64
    hand = get_hand()
    obj, half_width = make_object("cylinder_large", 0.625)
    grasps, _ = grasp_set(hand, obj, half_width, 16, 0)
    qs = grasps[[0, 1]]  # the two unperturbed base grasps of the benchmark set
    scene = build_grasp_scene(hand, obj, STRICT)
    vc = evaluate_grasps(hand, obj, qs, protocol=STRICT, scene=scene, backend="mujoco", workers=1)
    vm = evaluate_grasps(hand, obj, qs, protocol=STRICT, scene=scene, backend="mjx")
    assert vc.success.all(), "reference: C MuJoCo holds both grasps under strict"
    assert vm.finite.all() and vm.success.tolist() == vc.success.tolist()
    np.testing.assert_allclose(vm.init_penetration, vc.init_penetration, atol=2e-4)
    assert np.all(vm.displacement < STRICT.max_displacement)
