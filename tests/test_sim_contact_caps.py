"""MJX contact caps (``GraspProtocol.mjx_max_contacts`` / ``mjx_max_geom_pairs``): what they change and what not.

One ``mjx.collision`` of the closed cylinder grasp (no dynamics, a few seconds of compilation): with K contacts (here 24; the grasp touches with 19)
kept, MJX's contact buffer holds exactly the K deepest contacts of the uncapped buffer, so every touching contact
survives while K exceeds their count. C MuJoCo ignores the numerics: the capped scene's rollout is the uncapped one.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _grasp_cases import close_grasp, cylinder_object, get_hand

from sdjax.sim import SCENEDIFFUSER, GraspProtocol, build_grasp_scene, evaluate_grasps
from sdjax.sim import _mujoco_backend as mb
from sdjax.sim._common import qpos33_to_sim


def test_caps_validation_and_numerics():
    with pytest.raises(ValueError, match="mjx_max_contacts"):
        GraspProtocol(mjx_max_contacts=0)
    with pytest.raises(ValueError, match="mjx_max_geom_pairs"):
        GraspProtocol(mjx_max_geom_pairs=-3)
    pr = dataclasses.replace(SCENEDIFFUSER, mjx_max_geom_pairs=5, mjx_max_contacts=12)
    m = build_grasp_scene(get_hand(), cylinder_object(), pr).model
    names = [m.numeric(i).name for i in range(m.nnumeric)]
    assert dict(zip(names, m.numeric_data.tolist())) == {"max_geom_pairs": 5.0, "max_contact_points": 12.0}
    assert build_grasp_scene(get_hand(), cylinder_object(), SCENEDIFFUSER).model.nnumeric == 0


def test_c_mujoco_ignores_the_caps():
    hand, obj = get_hand(), cylinder_object()
    q = close_grasp(hand, obj)[None]
    pr = dataclasses.replace(SCENEDIFFUSER, mjx_max_geom_pairs=2, mjx_max_contacts=4)
    a = evaluate_grasps(hand, obj, q, protocol=SCENEDIFFUSER, backend="mujoco", workers=1)
    b = evaluate_grasps(hand, obj, q, protocol=pr, backend="mujoco", workers=1)
    assert a.success.tolist() == b.success.tolist() == [True]
    np.testing.assert_array_equal(a.displacement, b.displacement)


@pytest.mark.mjx
def test_capped_buffer_holds_the_deepest_contacts():
    import jax
    from mujoco import mjx

    hand, obj = get_hand(), cylinder_object()
    q = close_grasp(hand, obj)
    dists = {}
    for k in (-1, 24):
        pr = dataclasses.replace(SCENEDIFFUSER, mjx_max_contacts=k)
        sc = build_grasp_scene(hand, obj, pr)
        d = mb.initial_state(sc, sc.to_sim(qpos33_to_sim(q[None]))[0])
        mx = mjx.put_model(sc.model)
        dx = mjx.make_data(mx).replace(qpos=jax.numpy.asarray(d.qpos, jax.numpy.float32))
        out = jax.jit(lambda dx, mx=mx: mjx.collision(mx, mjx.kinematics(mx, dx)))(dx)
        dists[k] = np.sort(np.asarray(out._impl.contact.dist))
    full, capped = dists[-1], dists[24]
    assert len(full) == 46 and len(capped) == 24  # 17 capsule pairs x 2 + 3 box pairs x 4, then the cap
    touching = int((full < 0).sum())
    assert 0 < touching <= 24, f"the closed grasp should touch with 1..24 contacts, got {touching}"
    np.testing.assert_allclose(capped, full[:24], atol=1e-6)  # the 24 deepest, every touching one among them


def test_caps_grammar_and_rendered_speedup():
    from grasp_contact_caps import parse_caps
    from render_performance import _contact_caps_section

    assert parse_caps("-1:-1,6:64,-1:-1:fb,-1:-1:warp") == [(-1, -1, False, "jax"), (6, 64, False, "jax"),
                                                            (-1, -1, True, "jax"), (-1, -1, False, "warp")]
    for bad in ("6", "0:5", "a:b", "-2:4", "1:2:3", "1:2:gpu"):
        with pytest.raises(SystemExit, match="--caps"):
            parse_caps(bad)
    row = dict(machine="cpu", object="o", pieces=4, padded_pieces=4, grasps=8, ncon=184, success=0.5,
               agree_mujoco=1.0, agree_uncapped=1.0, command="c", date="d")
    cc = {"runs": [dict(row, max_geom_pairs=6, max_contacts=64, ncon=64, mjx_ms_per_test=50.0),
                   dict(row, max_geom_pairs=-1, max_contacts=-1, mjx_ms_per_test=200.0)],
          "mujoco": {"o/8": {"success": 0.75, "grasps": 8}}}
    text = _contact_caps_section(cc)
    lines = [ln for ln in text.splitlines() if ln.startswith("| cpu")]
    assert lines[0].split(" | ")[4:7] == ["jax", "none", "none"]  # the uncapped reference first
    assert "| jax | 6 | 64 |  | 64 | 50 | 4 | 0.5 | 0.75 |" in lines[1]  # 200 / 50 ms, C MuJoCo's success of the same set


def test_rendered_protocol_variants_speedup_and_flip_sentence():
    """The variants table divides by the preset's row of the same machine and batch; the sweep sentence sums flips."""
    from render_performance import _flip_sentence, _variants_section

    run = dict(backend="mjx", mjx_impl="jax", command="c", date="d")
    g = {"runs": [dict(run, machine="h100", protocol="scenediffuser", batch=4096, grasp_tests_per_s=50.0),
                  dict(run, machine="h200", protocol="scenediffuser", batch=4096, grasp_tests_per_s=80.0),
                  dict(run, machine="h100", protocol="scenediffuser:substeps=4", batch=4096, grasp_tests_per_s=125.0)],
         "backend_agreement_by_protocol": {"scenediffuser:substeps=4": dict(
             agreement=0.9, n=64, machine="h100", agreement_with_preset_mjx=0.7, agreement_with_preset_mujoco=0.8)}}
    text = _variants_section(g)
    row = next(line for line in text.splitlines() if "substeps=4" in line and line.startswith("| h100"))
    assert "| 125.0 | 2.5 |" in row and "| 0.7 | 0.8 |" in row  # 125 / 50 (h100), not / 80 (h200)
    assert "64-grasp" in text
    assert _variants_section({"runs": g["runs"][:2]}) == ""  # no variant rows: no section
    rows = [dict(agree_with_reference=1.0, flips_hold_vs_release=0.0),
            dict(agree_with_reference=0.75, flips_hold_vs_release=0.2),
            dict(agree_with_reference=0.75, flips_hold_vs_release=0.1)]
    assert "60%" in _flip_sentence(rows)  # (0.2 + 0.1) / (0.25 + 0.25)
    assert _flip_sentence([dict(agree_with_reference=0.5)]) == ""  # older sweeps carry no displacement columns
