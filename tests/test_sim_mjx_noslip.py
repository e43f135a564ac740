"""MJX noslip post-solver (``sdjax.sim._mjx_noslip``) against C MuJoCo's ``mj_solNoSlip`` on a pinch.

A free box (no gravity) squeezed between two static pads, under a small load along the pads: MuJoCo's soft friction
lets it creep; with noslip it holds. C MuJoCo runs its own noslip inside ``mj_forward``; MJX has none, so the
accelerations after ``mjx.forward`` + ``noslip`` must equal C MuJoCo's with ``noslip_iterations`` set, and differ
from both engines' without it. The model is tiny (8 contacts), so MJX compiles in seconds.
"""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest

from sdjax.sim import _mjx_noslip

PINCH = """<mujoco><option timestep="0.002" gravity="0 0 0" noslip_iterations="{ns}" cone="{cone}"/>
<worldbody>
<geom type="box" pos="-0.0595 0 0" size=".01 .04 .04" friction="1"/>
<geom type="box" pos="0.0595 0 0" size=".01 .04 .04" friction="1"/>
<body name="obj"><freejoint/><geom type="box" size=".05 .03 .03" mass="0.2" friction="1"/></body>
</worldbody></mujoco>"""
LOAD = (0.0, 0.3, 0.2)  # N, along the pads (the squeeze comes from the 0.5 mm overlap on each side)


def _pinch(noslip: int, steps: int, cone: str = "pyramidal"):
    m = mujoco.MjModel.from_xml_string(PINCH.format(ns=noslip, cone=cone))
    d = mujoco.MjData(m)
    d.xfrc_applied[1, :3] = LOAD
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return m, d


@pytest.mark.mjx
def test_noslip_matches_c_mujoco_forward_and_holds_the_pinch():
    from mujoco import mjx

    m, d = _pinch(0, 20)  # a moving state: the soft friction has let the box creep for 20 steps
    mujoco.mj_forward(m, d)
    qacc_soft = d.qacc[:3].copy()
    m.opt.noslip_iterations = 10
    mujoco.mj_forward(m, d)
    qacc_c = d.qacc[:3].copy()
    # noslip changes the answer a lot here (the creep is being braked), so agreeing with it is not trivial
    assert np.linalg.norm(qacc_c - qacc_soft) > 0.02

    mx, dx = mjx.put_model(m), mjx.put_data(m, d)
    out = jax.jit(lambda a, b: _mjx_noslip.noslip(a, mjx.forward(a, b), 10))(mx, dx)
    np.testing.assert_allclose(np.asarray(out.qacc[:3]), qacc_c, atol=2e-4)
    # the returned constraint force is the one the integrator will use: J^T f, f with the pyramid's edges >= 0
    f = np.asarray(out._impl.efc_force)
    np.testing.assert_allclose(np.asarray(out.qfrc_constraint), np.asarray(out._impl.efc_J).T @ f, atol=1e-4)
    assert f.min() >= -1e-7
    # the normal force of every contact (its edge sum) is what the main solver gave
    rows = _mjx_noslip.pyramid_rows(out)
    base = jax.jit(mjx.forward)(mx, dx)
    np.testing.assert_allclose(f[rows].sum(1), np.asarray(base._impl.efc_force)[rows].sum(1), rtol=1e-5, atol=1e-7)

    # 200 steps from rest: soft friction creeps ~0.1 mm in both engines; noslip holds the box in both
    def mjx_roll(step):
        m0, d0 = _pinch(0, 0)
        mx0, dx0 = mjx.put_model(m0), mjx.put_data(m0, d0)
        for _ in range(200):
            dx0 = step(mx0, dx0)
        return np.linalg.norm(np.asarray(dx0.qpos[:3]))

    soft_c = np.linalg.norm(_pinch(0, 200)[1].qpos[:3])
    held_c = np.linalg.norm(_pinch(10, 200)[1].qpos[:3])
    soft_m = mjx_roll(jax.jit(mjx.step))
    held_m = mjx_roll(jax.jit(lambda a, b: _mjx_noslip.step(a, b, 10)))
    assert soft_c > 1e-4 and soft_m > 1e-4, (soft_c, soft_m)
    assert held_c < 1e-5 and held_m < 1e-5, (held_c, held_m)


def test_noslip_refuses_what_it_does_not_implement():
    from mujoco import mjx

    m, d = _pinch(0, 0, cone="elliptic")
    mx, dx = mjx.put_model(m), mjx.put_data(m, d)
    with pytest.raises(ValueError, match="pyramidal"):
        _mjx_noslip.noslip(mx, dx, 10)
