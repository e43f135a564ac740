"""Grasp test (C MuJoCo): hand-made grasps around a cylinder (``_grasp_cases``), closed forms for the shared math."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _grasp_cases import away, close_grasp, cylinder_object, get_hand, opened

from sdjax.geometry.rotations import matrix_to_rot6d
from sdjax.sim import SCENEDIFFUSER, STRICT, GraspProtocol, build_grasp_scene, evaluate_grasps, get_protocol
from sdjax.sim._common import ObjectWrench, object_xfrc, phase_of_frame, qpos33_to_sim, squeeze_step
from sdjax.sim._mujoco_backend import hand_points_world, initial_state, squeeze_signal


@pytest.fixture(scope="module")
def setup():
    hand = get_hand()
    obj = cylinder_object()
    closed = close_grasp(hand, obj)
    scene = build_grasp_scene(hand, obj, SCENEDIFFUSER)
    return hand, obj, scene, closed


def test_friction_settings_reach_the_compiled_model(setup):
    """``cone`` / ``impratio`` / ``noslip_iterations`` go into the MjModel; the presets keep MuJoCo's defaults."""
    import mujoco

    hand, obj, scene, _ = setup
    assert scene.model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert scene.model.opt.impratio == 1.0 and scene.model.opt.noslip_iterations == 0
    pr = get_protocol("scenediffuser:cone=elliptic:impratio=3:noslip_iterations=5")
    assert (pr.cone, pr.impratio, pr.noslip_iterations) == ("elliptic", 3.0, 5)
    m = build_grasp_scene(hand, obj, pr).model
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == 3.0 and m.opt.noslip_iterations == 5
    for bad, msg in (("scenediffuser:cone=round", "cone"), ("scenediffuser:impratio=0", "impratio"),
                     ("scenediffuser:noslip_iterations=-1", "noslip")):
        with pytest.raises(ValueError, match=msg):
            get_protocol(bad)


def test_rigid_preset_verdicts_and_mjx_refusal(setup):
    """``scenediffuser_rigid`` (40 substeps + noslip) keeps the hand-made verdicts; MJX refuses noslip with elliptic
    cones (its noslip, ``sdjax.sim._mjx_noslip``, is pyramidal only) and the MuJoCo Warp route refuses noslip."""
    hand, obj, _, closed = setup
    pr = get_protocol("scenediffuser_rigid")
    assert (pr.substeps, pr.noslip_iterations) == (40, 10)
    assert dataclasses.replace(pr, name="scenediffuser", substeps=10, noslip_iterations=0) == SCENEDIFFUSER
    v = evaluate_grasps(hand, obj, np.stack([closed, opened(closed), away(closed)]), protocol=pr, backend="mujoco",
                        workers=2)
    assert v.success.tolist() == [True, False, False], v.displacement
    with pytest.raises(ValueError, match="pyramidal cones only"):
        evaluate_grasps(hand, obj, closed[None], protocol=dataclasses.replace(pr, cone="elliptic"), backend="mjx")
    from sdjax.sim import _mjx_warp

    with pytest.raises(ValueError, match="no noslip"):
        _mjx_warp._warp_model(build_grasp_scene(hand, obj, dataclasses.replace(pr, mjx_impl="warp")))


def test_closed_open_away_verdicts(setup):
    hand, obj, scene, closed = setup
    v = evaluate_grasps(hand, obj, np.stack([closed, opened(closed), away(closed)]), protocol="scenediffuser", backend="mujoco",
                        scene=scene, workers=2)
    assert v.success.tolist() == [True, False, False], (v.displacement, v.settle_displacement)
    assert np.all(v.displacement[0] < 0.005)  # held firmly, not marginally
    # a free object under 0.5 m/s^2 with linear damping 10 drifts ~3.7 cm per phase
    assert np.max(v.displacement[1]) > 0.03  # the open hand lets the object drift (free drift ~3.7 cm)
    # squeeze moved only finger joints, each by exactly +-0.5 rad or 0
    dq = v.targets[0, 6:] - closed[9:]
    assert np.allclose(dq[:2], 0.0)  # never the wrist
    assert set(np.round(np.abs(dq[2:]), 4)) <= {0.0, 0.5} and np.sum(np.abs(dq[2:]) > 0) >= 5


def test_deep_inside_has_large_penetration_and_fails_strict(setup):
    hand, obj, scene, closed = setup
    deep = closed.copy()
    deep[1] -= 0.03  # push the palm 3 cm into the cylinder (palm faces -y)
    v = evaluate_grasps(hand, obj, deep[None], protocol="strict", backend="mujoco", workers=1)
    assert v.init_penetration[0] > 0.02
    assert not v.success[0]
    from sdjax.tasks.grasp_metrics import penetration_depth

    pts = [hand_points_world(scene, initial_state(scene, scene.to_sim(qpos33_to_sim(q[None]))[0]))[0]
           for q in (deep, closed)]
    pen = penetration_depth(np.stack(pts), obj.points, obj.normals)
    assert pen[0] > 0.02 and pen[0] > pen[1] + 0.015  # metric (hand points vs object points) agrees


def test_timestep_choice_is_converged(setup):
    """1/600 s x 10 gives the same verdict and similar displacements as 1/1200 s x 20 on the closed grasp."""
    hand, obj, _, closed = setup
    fine = dataclasses.replace(SCENEDIFFUSER, substeps=20)
    v1 = evaluate_grasps(hand, obj, closed[None], protocol=SCENEDIFFUSER, workers=1)
    v2 = evaluate_grasps(hand, obj, closed[None], protocol=fine, workers=1)
    assert v1.success[0] and v2.success[0]
    assert np.max(np.abs(v1.displacement - v2.displacement)) < 0.003


def test_squeeze_signal_matches_finite_differences(setup):
    """s_j = sum_i n_i . dp_i/dq_j over contacting points, checked against central differences of sum n_i . p_i."""
    hand, obj, scene, closed = setup
    q30 = scene.to_sim(qpos33_to_sim(closed[None]))[0]
    d = initial_state(scene, q30)
    s = squeeze_signal(scene, d)
    from scipy.spatial import cKDTree

    p0, n0 = hand_points_world(scene, d)
    mask = cKDTree(scene.obj_points).query(p0)[0] < scene.protocol.squeeze_contact_dist
    assert mask.sum() > 5
    h = 1e-6
    for j in [int(np.argmax(np.abs(s * scene.finger_mask))), 0, 7]:
        vals = []
        for sgn in (1, -1):
            q = q30.copy()
            q[j] += sgn * h
            pj, _ = hand_points_world(scene, initial_state(scene, q))
            vals.append(np.sum(n0[mask] * pj[mask]))
        np.testing.assert_allclose(s[j], (vals[0] - vals[1]) / (2 * h), rtol=1e-4, atol=1e-6)


def test_object_xfrc_closed_forms():
    pr = SCENEDIFFUSER
    com = np.array([0.01, -0.02, 0.03])
    I = np.diag([1e-3, 2e-3, 3e-3])
    q = np.array([0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0])
    zero = np.zeros(6)
    f = object_xfrc(np, pr, q, zero, 2, 2.0, com, I, 1e-3)  # +y push, at rest
    F = np.array([0.0, 0.5, 0.0])
    np.testing.assert_allclose(f[:3], F)
    np.testing.assert_allclose(f[3:], np.cross(-com, F))  # force at the origin = force at COM + (o - c) x F
    v = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 2.0])
    f = object_xfrc(np, pr, q, v, -1, 2.0, com, I, 1e-3)
    v_com = v[:3] + np.cross(v[3:], com)
    np.testing.assert_allclose(f[:3], -10 * 2.0 * v_com)
    np.testing.assert_allclose(f[3:], -100 * I @ v[3:])
    g = object_xfrc(np, STRICT, q, v, 5, 2.0, com, I, 1e-3)  # -z gravity, no damping
    np.testing.assert_allclose(g, [0, 0, -2.0 * 9.81, 0, 0, 0])


@pytest.mark.parametrize("protocol", [SCENEDIFFUSER, STRICT], ids=["scenediffuser", "strict"])
def test_scalar_wrench_equals_object_xfrc(protocol):
    """C MuJoCo's scalar wrench against the array form the MJX backend uses, on random states of every phase."""
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = np.r_[rng.normal(size=3), rng.normal(size=4)]
        q[3:] /= np.linalg.norm(q[3:])
        v, com, A = rng.normal(size=6), 0.03 * rng.normal(size=3), rng.normal(size=(3, 3))
        inertia = 1e-3 * A @ A.T
        phase = int(rng.integers(-1, 6))
        got = ObjectWrench(protocol, 0.3, com, inertia, 2e-4)(q.tolist(), v.tolist(), phase)
        np.testing.assert_allclose(got, object_xfrc(np, protocol, q, v, phase, 0.3, com, inertia, 2e-4),
                                   rtol=1e-12, atol=1e-14)


def test_phase_and_squeeze_step_and_conversion():
    pr = SCENEDIFFUSER
    assert [int(phase_of_frame(f, pr)) for f in (0, 199, 200, 249, 250, 499)] == [-1, -1, 0, 0, 1, 5]
    mask = np.array([False] * 6 + [True] * 24)
    s = np.r_[np.ones(6), 3.0, -2.0, 0.0, np.zeros(21)]
    st = squeeze_step(s, mask, 0.5)
    np.testing.assert_allclose(st[:9], [0] * 6 + [0.5, -0.5, 0.0], atol=1e-8)
    rng = np.random.default_rng(0)
    from sdjax.geometry.rotations import euler_xyz_to_matrix

    e = rng.uniform(-1.2, 1.2, size=(4, 3))
    R = np.stack([np.asarray(euler_xyz_to_matrix(x)) for x in e])
    q33 = np.concatenate([rng.normal(size=(4, 3)), np.stack([np.asarray(matrix_to_rot6d(r)) for r in R]),
                          rng.normal(size=(4, 24))], axis=1)
    q30 = qpos33_to_sim(q33)
    np.testing.assert_allclose(q30[:, 3:6], e, atol=1e-5)
    with pytest.raises(ValueError, match=r"qpos33: expected \(B, 33\)"):
        qpos33_to_sim(np.zeros((2, 30)))


def test_protocol_validation():
    with pytest.raises(ValueError, match="load"):
        GraspProtocol(load="wind")
    with pytest.raises(ValueError, match="protocol: expected one of"):
        get_protocol("isaac")
    assert get_protocol("strict").max_init_penetration == 0.005
    assert SCENEDIFFUSER.num_frames == 500 and abs(SCENEDIFFUSER.timestep - 1 / 600) < 1e-12


def test_protocol_variant_spec():
    """``PRESET:FIELD=VALUE...`` replaces exactly those fields, typed like the preset's, and names the variant."""
    v = get_protocol("scenediffuser:substeps=4:mjx_max_geom_pairs=6:solref=0.004/1:mjx_float64=true")
    assert v == dataclasses.replace(SCENEDIFFUSER, name="scenediffuser:substeps=4:mjx_max_geom_pairs=6:solref=0.004/1"
                                    ":mjx_float64=true", substeps=4, mjx_max_geom_pairs=6, solref=(0.004, 1.0),
                                    mjx_float64=True)
    assert abs(v.timestep - 1 / 240) < 1e-12 and isinstance(v.substeps, int)
    assert get_protocol("strict:max_init_penetration=none").max_init_penetration is None
    assert get_protocol("scenediffuser:max_init_penetration=0.005").max_init_penetration == 0.005
    for bad, msg in (("scenediffuser:substeps", "FIELD=VALUE"), ("scenediffuser:bogus=1", "FIELD=VALUE"),
                     ("scenediffuser:name=x", "FIELD=VALUE"), ("scenediffuser:substeps=four", "cannot read substeps"),
                     ("scenediffuser:solref=0.1", "cannot read solref"), ("scenediffuser:substeps=0", "substeps"),
                     ("isaac:substeps=4", "protocol: expected one of")):
        with pytest.raises(ValueError, match=msg):
            get_protocol(bad)
