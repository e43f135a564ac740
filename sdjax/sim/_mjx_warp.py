"""The grasp test's rollout in MJX's Warp implementation (``mjx.put_model(..., impl='warp')``, MuJoCo Warp).

MJX's JAX implementation runs every hand-piece pair's narrow phase each step and misses deep capsule contacts
(``evals/mjx_contact_coverage.py``). MuJoCo Warp has a real broad phase and the C engine's collision routines
(GJK / EPA / multi-contact), so its trajectories follow C MuJoCo's: on the hand-made grasp cases every load phase's
displacement stays within 0.1 mm of C MuJoCo's (float32 against float64; ``tests/test_sim_mjx_warp.py``), where the
JAX implementation's held grasps differ by up to 1 cm.

Used when ``GraspProtocol.mjx_impl == "warp"`` (needs the ``warp-lang`` package, which mujoco-mjx 3.17 pins at
1.18.0). The initial stage (hand placement, squeeze targets, initial penetration) stays the JAX program of
``sdjax.sim._mjx_backend`` (one kinematics + collision pass, compiled once per model structure, with the capsule
fallback so no deep contact is missed); the 5000-step rollout runs in Warp, one compiled rollout per object (a
Warp model's meshes are not batched over worlds, so rows are grouped by object; the XLA side of a rollout is small
and the Warp kernels compile once per process, cached on disk by Warp).

Capacity: every world (grasp) gets ``protocol.mjx_warp_contacts`` contact slots and ``4 x`` as many constraint rows
(pyramidal cone, condim 3) plus two per joint (limits). A world that overflows them is reported through
``RuntimeError`` (its contacts would silently drop), naming the protocol field to raise.
"""

from __future__ import annotations

import copy
import functools
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from sdjax.sim._common import phase_of_frame

WARP_INSTALL_HINT = ("GraspProtocol(mjx_impl='warp') needs the warp-lang package (mujoco-mjx 3.17 pins "
                     "warp-lang==1.18.0): pip install warp-lang==1.18.0")


def check_available() -> None:
    """Raise ``RuntimeError`` with the install command when ``warp-lang`` cannot be imported."""
    try:
        import warp  # noqa: F401
    except ImportError:
        raise RuntimeError(WARP_INSTALL_HINT) from None


def warp_mjmodel(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of the scene's ``MjModel`` that MuJoCo Warp accepts: ``mjDSBL_AUTORESET`` (a C-engine-only flag, set so
    C MuJoCo lets instabilities show as NaN) is cleared; Warp never resets a world, so NaNs show there too."""
    m = copy.deepcopy(model)
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    return m


BUFFER_OVERFLOW_BITS = 0b1_1001_1111
"""MuJoCo Warp ``OverflowType`` bits of full buffers (constraint rows, non-zeros, broad / narrow phase, CCD, islands,
EPA horizon): contacts or rows were dropped. The solver's iteration-limit bits (9, 10) are not errors: C MuJoCo
stops at the same limits."""


@functools.lru_cache(maxsize=64)
def _warp_model(scene):
    if scene.protocol.noslip_iterations > 0:
        raise ValueError(f"protocol {scene.protocol.name!r} sets noslip_iterations; the MuJoCo Warp route "
                         "(mjx_impl='warp') has no noslip here: use mjx_impl='jax' or the C MuJoCo backend")
    check_available()
    mw = warp_mjmodel(scene.model)
    mx = mjx.put_model(mw, impl="warp")
    opt = mx.opt.replace(_impl=mx.opt._impl.replace(warn_overflow=0))  # flags come back as data; no host prints
    return mw, mx.replace(opt=opt)


_ROLLOUTS: dict = {}
"""(id(scene), b) -> (scene, compiled rollout)."""


def _rollout_fn(scene, b: int, static):
    """Jitted (b,) rollout of one object's grasps: (qpos (b, nq), ctrl (b, nu), ObjectArrays) -> (frame_pos
    (b, F + 1, 3), finite (b,), overflow (b,) int). Each substep is ``_mjx_backend.protocol_substep`` on the Warp
    model."""
    from sdjax.sim._mjx_backend import protocol_substep

    mw, mx = _warp_model(scene)
    pr = scene.protocol
    cap = int(pr.mjx_warp_contacts)
    d0 = mjx.make_data(mw, impl="warp", naconmax=b * cap, njmax=4 * cap + 2 * mw.njnt)
    qa = int(scene.obj_qpos_adr)

    def one(qpos, ctrl, o):
        def frame(carry, f):
            d, ovf = carry
            phase = phase_of_frame(f, pr)
            d = jax.lax.fori_loop(0, pr.substeps, lambda _, x: protocol_substep(mx, o, x, phase, static), d)
            return (d, ovf | d._impl.overflow.reshape(-1)[0].astype(jnp.int32)), d.qpos[qa:qa + 3]

        d = d0.replace(qpos=qpos.astype(d0.qpos.dtype), ctrl=ctrl.astype(d0.ctrl.dtype))
        pos0 = d.qpos[qa:qa + 3]
        (d, ovf), pos = jax.lax.scan(frame, (d, jnp.zeros((), jnp.int32)), jnp.arange(pr.num_frames))
        pos = jnp.concatenate([pos0[None], pos], axis=0)
        return pos, jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(pos)), ovf

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


def rollout(scene, qpos, ctrl, n: int, o, static, timings: dict | None = None):
    """Run the protocol's frames for the grasps of one object from their initial state.

    Args:
      scene: the object's ``GraspScene``.
      qpos: (b, nq) initial positions (hand at the grasp, object at the identity), float32, rows padded to the
        static batch size (bucket) b; a jax array stays on the device.
      ctrl: (b, nu) PD targets (the squeezed grasp), padded as ``qpos``.
      n: the number of real rows (the first n; n <= b); only they are checked for overflow and returned.
      o: the object's ``_mjx_backend.ObjectArrays`` (float32; not stacked).
      static: the program's ``_mjx_backend._Static`` (protocol and object addresses).
      timings: optional dict; ``compile_s`` and ``run_s`` are added.
    Returns:
      frame_pos (n, F + 1, 3) float64, finite (n,) bool.
    Raises:
      RuntimeError: warp-lang missing, or a world overflowed its contact / constraint capacity.
    """
    b = qpos.shape[0]
    if ctrl.shape[0] != b or not 0 < n <= b:
        raise ValueError(f"rollout: qpos has {b} rows, ctrl {ctrl.shape[0]}, n = {n}; want equal rows and 0 < n <= b")
    args = (jnp.asarray(qpos, jnp.float32), jnp.asarray(ctrl, jnp.float32),
            jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), o))
    key = (id(scene), b)
    t0 = time.perf_counter()
    if key not in _ROLLOUTS:
        _ROLLOUTS[key] = (scene, _rollout_fn(scene, b, static).lower(*args).compile())  # scene kept: id stays unique
    compiled = _ROLLOUTS[key][1]
    t1 = time.perf_counter()
    pos, finite, ovf = jax.block_until_ready(compiled(*args))
    t2 = time.perf_counter()
    if timings is not None:
        timings["compile_s"] = timings.get("compile_s", 0.0) + (t1 - t0)
        timings["run_s"] = timings.get("run_s", 0.0) + (t2 - t1)
    ovf = np.asarray(ovf)[:n] & BUFFER_OVERFLOW_BITS
    if np.any(ovf):
        raise RuntimeError(f"MuJoCo Warp: {int(np.count_nonzero(ovf))} of {n} grasps of {scene.object_name!r} "
                           f"overflowed their buffers (overflow bits {sorted(set(ovf[ovf != 0].tolist()))}); raise "
                           f"GraspProtocol.mjx_warp_contacts (now {scene.protocol.mjx_warp_contacts})")
    return np.asarray(pos, np.float64)[:n], np.asarray(finite, bool)[:n]
