"""Kinematic finger closing (``sdjax.synth._closing``): masks from the kinematic tree, closing in free space
against the closed form, and stopping at contact on a cube."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.data.primitives import make_primitive
from sdjax.data.sdf import sdf_value
from sdjax.data.sim_object import build_sim_object
from sdjax.robots import fk, link_points, load_hand, pose_to_qpos33, qpos33_to_pose
from sdjax.synth import build_synth_hand, synth_object
from sdjax.synth._closing import CLOSING_JOINTS, close_fingers
from sdjax.synth._optimize import _rotation_between

STEP, MARGIN = 0.02, 0.002


@pytest.fixture(scope="module")
def setup():
    hand = load_hand("shadowhand", points_per_link=16)
    obj = build_sim_object(make_primitive("cube_medium"), "cube_medium")
    return hand, build_synth_hand(hand), synth_object(obj, n_points=128)


def test_masks_follow_the_tree(setup):
    hand, sh, _ = setup
    names, links = list(hand.joint_names), list(hand.link_names)
    cj, carried = np.asarray(sh.close_joint), np.asarray(sh.carried)
    assert [n for n, c in zip(names, cj) if c] == [n for n in names if n in CLOSING_JOINTS]
    assert cj.sum() == 15
    row = carried[names.index("FFJ3")]
    assert {links[i] for i in np.where(row)[0]} == {"ffproximal", "ffmiddle", "ffdistal"}
    row = carried[names.index("FFJ1")]
    assert {links[i] for i in np.where(row)[0]} == {"ffdistal"}
    assert carried[names.index("THJ1")].sum() == 1 and carried[names.index("WRJ1")].sum() > 20  # wrist carries all


def _closed(sh, so, qpos, steps):
    return np.asarray(jax.jit(lambda x: close_fingers(sh.kin, sh.close_joint, sh.carried, so.sdf, x, steps=steps,
                                                       step=STEP, margin=MARGIN))(qpos))


def _pose_facing(sh, gap):
    """Palm facing the cube's +x face from ``gap`` m, fingers half open."""
    R = _rotation_between(sh.palm_normal, jnp.array([-1.0, 0.0, 0.0]))
    lo, hi = np.asarray(sh.kin.lower), np.asarray(sh.kin.upper)
    q = jnp.asarray(np.clip(np.zeros_like(lo), lo, hi))
    return pose_to_qpos33(jnp.array([0.03 + gap, 0.0, 0.0]) - R @ sh.palm_centre, R, q)


def test_free_space_closes_to_the_limits(setup):
    _, sh, so = setup
    q0 = _pose_facing(sh, 0.5)
    out = _closed(sh, so, q0, steps=30)
    cj, lo, hi = np.asarray(sh.close_joint) > 0, np.asarray(sh.kin.lower), np.asarray(sh.kin.upper)
    want = np.asarray(q0).copy()
    want[9:][cj] = np.minimum(np.asarray(q0)[9:][cj] + 30 * STEP, hi[cj])
    np.testing.assert_allclose(out, want, atol=1e-5)
    assert np.all(out[9:][cj] > np.asarray(q0)[9:][cj])  # all moved; 0.6 rad is below every upper limit but THJ2's
    np.testing.assert_allclose(_closed(sh, so, q0, steps=200)[9:][cj], hi[cj], atol=1e-6)


def test_closing_stops_at_contact(setup):
    _, sh, so = setup
    q0 = _pose_facing(sh, 0.01)
    out = _closed(sh, so, q0, steps=150)
    t, R, q = qpos33_to_pose(jnp.asarray(out))
    pos, rot = fk(sh.kin, t, R, q)
    pts, _ = link_points(sh.kin, pos, rot)
    d = np.asarray(jax.vmap(lambda p: sdf_value(so.sdf, p))(pts))
    link_min = np.full(len(sh.kin.parents), np.inf)
    np.minimum.at(link_min, np.asarray(sh.kin.point_link), d)
    cj, hi, carried = np.asarray(sh.close_joint) > 0, np.asarray(sh.kin.upper), np.asarray(sh.carried) > 0
    at_limit = np.isclose(np.asarray(q), hi, atol=1e-6)
    blocked = np.array([np.any(link_min[carried[j]] < MARGIN) for j in range(len(cj))])
    assert np.all(at_limit[cj] | blocked[cj])  # every closing joint ran to its limit or touches
    assert blocked[cj].sum() >= 6  # the fingers reached the cube
    assert d.min() > -0.006  # stopped within about a step of contact (2 mm per 0.02 rad at 10 cm), not through it


def test_cli_close_steps_option():
    from sdjax.cli.synth import build_parser, config_from_args

    p = build_parser()
    cfg = config_from_args(p.parse_args(["--preset", "small", "--out", "x", "--close-steps", "80"]))
    assert cfg.synth.close_steps == 80
    with pytest.raises(SystemExit, match="close-steps"):
        config_from_args(p.parse_args(["--preset", "small", "--out", "x", "--close-steps", "-1"]))


def test_synthesize_with_closing_only_advances_closing_joints(setup):
    from sdjax.synth import SynthConfig, grasp_energy, synthesize

    _, sh, so = setup
    key = jax.random.PRNGKey(3)
    base = SynthConfig(num_steps=4, num_contacts=4)
    a = synthesize(sh, so, key, 3, base)
    b = synthesize(sh, so, key, 3, dataclasses.replace(base, close_steps=10))
    qa, qb = np.asarray(a.qpos), np.asarray(b.qpos)
    cj = np.asarray(sh.close_joint) > 0
    np.testing.assert_allclose(qb[:, :9], qa[:, :9], atol=1e-6)  # root pose untouched
    np.testing.assert_allclose(qb[:, 9:][:, ~cj], qa[:, 9:][:, ~cj], atol=1e-6)
    d = qb[:, 9:][:, cj] - qa[:, 9:][:, cj]
    assert np.all(d >= -1e-6) and np.all(d <= 10 * STEP + 1e-6) and d.max() > 0
    want = jax.vmap(lambda q, c: grasp_energy(sh, so, q, c))(b.qpos, b.contact_idx)
    np.testing.assert_allclose(np.asarray(b.energy), np.asarray(want), rtol=1e-5)  # energy of the closed grasp
