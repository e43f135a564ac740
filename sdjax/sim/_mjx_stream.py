"""Early-exit streaming MJX grasp test: a fixed batch of slots, each grasp stops at its first failed push phase and
its slot is refilled with the next pending grasp.

``run_batch_mjx_multi`` simulates every grasp for the whole protocol (``settle_frames + 6 * phase_frames`` frames,
500 for the presets), although the verdict is already decided when a push phase fails: success needs all six
phases to pass. In the synthesis pipeline's candidate stream about 60 % of the candidates fail already in the first
push phase (+x), so stopping a grasp there and giving its batch slot to a new grasp cuts the mean frames per grasp
from 500 to about 330, i.e. about 1.5x more grasp tests per second on a GPU, where the batch size is fixed.

**Procedure.** ``run_stream_mjx`` keeps ``slots`` simulation slots on the device (one compiled program set per
(model structure, slots, block_frames)). Each slot holds one grasp and its own frame counter. One jitted *block*
advances every slot by ``block_frames`` frames, each slot under the load of *its own* phase
(``phase_of_frame(frame, protocol)`` per slot), with ``_mjx_backend._run``'s substep (``protocol_substep``: object
wrench, then ``mjx.step``), and returns the object origin of every slot after the block. The host then,
for every slot that reached the end of a push phase, computes that phase's displacement from the origin stored at the
phase start: ``>= max_displacement`` or non-finite finishes the grasp (failed), a sixth passed phase finishes it
(passed). Free slots are refilled with the next pending grasps by a jitted *init* over all slots (initial
penetration, squeeze targets, ctrl: ``_mjx_backend.grasp_test_init``, as in ``_run``) merged into the slot
state under a boolean mask (``jnp.where``), so all shapes stay static. When no grasp is pending, the blocks go on until
every occupied slot is finished; idle slots keep simulating whatever they hold and are ignored. That tail costs up
to one protocol per slot, so the device work falls with the grasp frames only for B much larger than S: on 16
grasps with 8 slots (full protocol, CPU) the grasps needed 391 frames each but the slots ran 8000 frames, as many as
the batched test.

**Exactness.** Within this module's programs the early exit changes no verdict and no number. A slot's
trajectory depends only on its grasp: the frames are split into blocks with the state kept on the device in between,
and ``vmap`` keeps the slots independent -- MJX's solver ``while_loop`` s run until every slot has converged, but a
converged slot's state is frozen (selected, not updated), so the other grasps in the batch, their phases and the slot
a grasp lands in never change its result. A failed phase or a non-finite object origin can never be undone, so
stopping there keeps ``success``; passed grasps run all frames; only phases that were not run are missing
(``displacement`` NaN, ``direction_ok`` False). ``tests/test_sim_mjx_stream.py`` checks this bit for bit against
``early_exit=False`` (every grasp through the whole protocol, other slot neighbours).

Against ``run_batch_mjx_multi`` + ``verdicts_from_trajectories`` the per-grasp operations are the same (the init and
the substep are ``_run``'s functions) and so is the pass rule, but the XLA program is another one, and XLA
rounds differently between programs (it does so between bucket sizes of ``run_batch_mjx_multi`` itself).
Near-rigid contacts and the Newton solver's tolerance stop amplify last-bit differences: on the 2-core CPU, after
120 frames, held grasps differ by up to 3 mm between buckets 8 and 16 of ``run_batch_mjx_multi``, and this module's
8-slot programs reproduce bucket 16 bit for bit but not bucket 8; free (released) objects agree to 1e-9 m, initial
penetrations and squeeze targets exactly. Verdicts therefore agree as well as two bucket sizes of the batched test
agree with each other: all 12 / 16 grasps of the test sets at 8 slots; at 4 slots one unstable held grasp of 16
(5.2 mm in one phase in the batch) lost its object in the stream's first push. Bit-identical results in both
paths would need ``run_batch_mjx_multi`` to run this module's block program (``early_exit=False``).

**Initial penetration.** When the protocol sets ``max_init_penetration`` (``strict``), a grasp whose initial
penetration exceeds it fails whatever the rollout does; with ``skip_penetrating=True`` (default) it is not simulated
at all (``frames_run`` 0) and its slot is refilled at once.

Shapes and units: B input grasps, S slots; positions in m, frames of ``protocol.frame_dt`` s. MJX runs in the
protocol's precision (float32, or float64 under ``jax.enable_x64`` for ``mjx_float64``). With several local devices
(``program.mesh``) the slot axis is sharded over the mesh's ``'data'`` axis (``slots`` must be a multiple of the
device count); the host loop is the same.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from sdjax.sim._common import phase_of_frame
from sdjax.sim._mjx_backend import (INIT_MAP_BATCH, MjxProgram, _check_q30, _float, _spec, _Static, grasp_test_init,
                                    contact_routines, model_fn, precision, protocol_substep, structure_key)
from sdjax.sim._protocol import DIRECTIONS

N_PHASES = len(DIRECTIONS)


class SlotState(NamedTuple):
    """Device state of the S slots (every leaf has the leading slot axis).

    Attributes:
      data: ``mjx.Data`` batched over slots.
      obj_idx: (S,) int32, the slot's row into ``program.scenes``.
      frame: (S,) int32, frames simulated of the slot's grasp.
      pos_finite: (S,) bool, the object origin stayed finite after every frame simulated so far.
    """

    data: mjx.Data
    obj_idx: jax.Array
    frame: jax.Array
    pos_finite: jax.Array


def _init_slots(mx, obj_leaves, hand, objs, obj_idx, q30, *, static: _Static):
    """Fresh slot states of S grasps: the initial stage of ``_run`` (pose, collision, squeeze, PD targets).

    Args:
      mx, obj_leaves, hand, objs: the ``MjxProgram`` arrays.
      obj_idx: (S,) int32 object rows.  q30: (S, 30) simulator-convention hand DoF (the protocol's float dtype).
    Returns:
      (SlotState with frame 0 and pos_finite True, init_pen (S,) m, targets (S, 30) PD targets, pos0 (S, 3) m
      initial object origin).
    """
    qa = static.obj_qpos_adr
    model_of, object_of = model_fn(mx, obj_leaves, objs, static)
    d0 = mjx.make_data(mx)
    q30 = q30.astype(d0.qpos.dtype)

    def init_one(i, q):  # _run's initial stage
        return grasp_test_init(model_of(i), object_of(i), d0, hand, q, static)

    S = q30.shape[0]
    qpos, ctrl, pen, targets = jax.lax.map(lambda a: init_one(*a), (obj_idx, q30), batch_size=min(INIT_MAP_BATCH, S))
    data = jax.vmap(lambda qp, c: d0.replace(qpos=qp, ctrl=c))(qpos, ctrl)
    state = SlotState(data, obj_idx.astype(jnp.int32), jnp.zeros(S, jnp.int32), jnp.ones(S, bool))
    return state, pen, targets, qpos[:, qa:qa + 3]


def _refill(state: SlotState, fresh: SlotState, mask) -> SlotState:
    """Slot states with the slots where ``mask`` (S,) bool is True replaced by ``fresh``'s."""
    def pick(new, old):
        return jnp.where(mask.reshape(mask.shape + (1,) * (new.ndim - 1)), new, old)

    return jax.tree_util.tree_map(pick, fresh, state)


def _block(mx, obj_leaves, hand, objs, state: SlotState, *, static: _Static, block_frames: int):
    """Advance every slot by ``block_frames`` frames under the load of its own phase.

    Per slot and frame: ``substeps`` x (object wrench into ``xfrc_applied``, ``mjx.step``), exactly as
    ``_run``'s ``rollout_one``; the phase comes from the slot's frame counter (frames past the protocol, which only
    idle slots reach, keep the last direction).

    Returns:
      (SlotState after the block (frame + block_frames, pos_finite updated over every frame), pos (S, 3) object
      origin after the block (m), qpos_finite (S,) bool, the whole qpos finite after the block).
    """
    del hand  # part of the common signature; the rollout needs no hand arrays
    pr = static.protocol
    qa = static.obj_qpos_adr
    model_of, object_of = model_fn(mx, obj_leaves, objs, static)

    def run_slot(i, d, f0, fin):
        m, o = model_of(i), object_of(i)

        def frame(carry, j):
            d, fin = carry
            phase = jnp.minimum(phase_of_frame(f0 + j, pr), N_PHASES - 1)
            d = jax.lax.fori_loop(0, pr.substeps, lambda _, x: protocol_substep(m, o, x, phase, static), d)
            return (d, fin & jnp.all(jnp.isfinite(d.qpos[qa:qa + 3]))), None

        (d, fin), _ = jax.lax.scan(frame, (d, fin), jnp.arange(block_frames, dtype=f0.dtype))
        return d, fin, d.qpos[qa:qa + 3], jnp.all(jnp.isfinite(d.qpos))

    d, fin, pos, qfin = jax.vmap(run_slot)(state.obj_idx, state.data, state.frame, state.pos_finite)
    return SlotState(d, state.obj_idx, state.frame + block_frames, fin), pos, qfin


class _StreamPrograms(NamedTuple):
    init: object  # compiled _init_slots
    refill: object  # compiled _refill
    block: object  # compiled _block


_COMPILED: dict = {}


def _stream_key(prog: MjxProgram, slots: int, block_frames: int):
    return (*structure_key(prog), slots, block_frames)


def _lower_stream(prog: MjxProgram, slots: int, block_frames: int) -> dict:
    """The init / refill / block programs for ``slots`` slots, traced and lowered (not yet compiled)."""
    args = (prog.mx, prog.obj_leaves, prog.hand, prog.objs)
    sh = prog.sharding()
    rep = None if sh is None else jax.sharding.NamedSharding(prog.mesh, jax.sharding.PartitionSpec())
    out = {} if sh is None else {"out_shardings": sh}  # every output has the leading slot axis
    specs = jax.tree_util.tree_map(lambda a: _spec(a, rep), args)
    dt = _float(prog.static.protocol)
    idx_spec = _spec(np.zeros(slots, np.int32), sh)
    q_spec = _spec(np.zeros((slots, 30), dt), sh)
    init = jax.jit(functools.partial(_init_slots, static=prog.static), **out)
    state_shape = jax.eval_shape(init, *specs, idx_spec, q_spec)[0]
    state_spec = jax.tree_util.tree_map(lambda a: _spec(a, sh), state_shape)
    refill = jax.jit(_refill, **out)
    block = jax.jit(functools.partial(_block, static=prog.static, block_frames=block_frames), **out)
    with contact_routines(prog.static.protocol):
        return {"init": init.lower(*specs, idx_spec, q_spec),
                "refill": refill.lower(state_spec, state_spec, _spec(np.zeros(slots, bool), sh)),
                "block": block.lower(*specs, state_spec)}


def _compiled_stream(prog: MjxProgram, slots: int, block_frames: int) -> _StreamPrograms:
    """AOT-compiled init / refill / block programs for ``slots`` slots, cached by model structure, argument shapes,
    constants, slots and block length (so compile time is measured apart from run time, as ``_compiled`` does)."""
    key = _stream_key(prog, slots, block_frames)
    if key not in _COMPILED:
        lowered = _lower_stream(prog, slots, block_frames)
        _COMPILED[key] = _StreamPrograms(**{k: v.compile() for k, v in lowered.items()})
    return _COMPILED[key]


def precompile_stream(programs, slots, block_frames: int | None = None, threads: int | None = None) -> float:
    """Compile the stream programs of several ``MjxProgram`` s (e.g. one per piece bucket) side by side; returns wall
    seconds. ``slots``: one S for all programs, or a sequence with one S per program. Tracing runs one program after
    another, the XLA compiles together in threads (``sdjax.sim._mjx_backend.compile_side_by_side``); programs already
    compiled are skipped, so a later ``run_stream_mjx`` with the same ``slots`` and ``block_frames`` finds them
    ready."""
    from sdjax.sim._mjx_backend import compile_side_by_side

    programs = list(programs)
    per = [int(slots)] * len(programs) if np.ndim(slots) == 0 else [int(v) for v in slots]
    if len(per) != len(programs):
        raise ValueError(f"slots: expected one value or one per program ({len(programs)}), got {len(per)}")
    t0 = time.perf_counter()
    lowered = {}  # (stream key, program name) -> lowered program
    for prog, S in zip(programs, per):
        pr = prog.static.protocol
        bf = _check_block_frames(pr, block_frames)
        key = _stream_key(prog, S, bf)
        if key in _COMPILED or (key, "init") in lowered:
            continue
        with precision(pr):
            lowered.update({(key, n): low for n, low in _lower_stream(prog, S, bf).items()})
    done = compile_side_by_side(lowered, threads)
    for key in dict.fromkeys(k for k, _ in done):
        _COMPILED[key] = _StreamPrograms(**{n: done[(key, n)] for n in _StreamPrograms._fields})
    return time.perf_counter() - t0


def _check_block_frames(protocol, block_frames) -> int:
    s, p = int(protocol.settle_frames), int(protocol.phase_frames)
    b = p if block_frames is None else int(block_frames)
    if b < 1 or s % b or p % b:
        g = math.gcd(s, p)
        what = "the default block (phase_frames)" if block_frames is None else f"block_frames={block_frames!r}"
        raise ValueError(f"{what} must divide settle_frames={s} and phase_frames={p} so every phase ends at a block "
                         f"boundary; pass block_frames={g} (their gcd) or a divisor of it")
    return b


def _empty_result(B: int) -> dict:
    return {
        "success": np.zeros(B, bool),
        "displacement": np.full((B, N_PHASES), np.nan),
        "direction_ok": np.zeros((B, N_PHASES), bool),
        "init_penetration": np.full(B, np.nan),
        "settle_displacement": np.full(B, np.nan),
        "targets": np.full((B, 30), np.nan),
        "finite": np.zeros(B, bool),
        "frames_run": np.zeros(B, np.int64),
    }


def run_stream_mjx(program: MjxProgram, obj_idx: np.ndarray, q30: np.ndarray, *, slots: int,
                   block_frames: int | None = None, early_exit: bool = True, skip_penetrating: bool = True,
                   timings: dict | None = None) -> dict:
    """Grasp test of B grasps with early exit: each grasp stops at its first failed push phase, its slot takes the
    next grasp. Same verdicts as ``run_batch_mjx_multi`` + ``verdicts_from_trajectories`` (see the module docstring).

    Args:
      program: ``program_for_scenes`` result (one or more scenes of equal structure).
      obj_idx: (B,) int, row -> index into ``program.scenes``.
      q30: (B, 30) simulator-convention hand DoF (that row's ``GraspScene.to_sim`` applied).
      slots: S, the static batch of simulation slots (one compiled program set per structure and S; a multiple of
        the device count). S > B works (the extra slots idle).
      block_frames: frames per jitted block (default ``phase_frames``); must divide ``settle_frames`` and
        ``phase_frames``. Shorter blocks stop failures sooner only by what a phase end allows (verdicts are decided
        at phase ends), so the default is the cheapest in host round trips.
      early_exit: stop a grasp at its first failed phase (or non-finite object origin). False runs every grasp
        through the whole protocol in the same programs (the batched test's rollouts, slots refilled only by
        finished grasps), e.g. to check the early exit or to keep every phase's displacement.
      skip_penetrating: with ``protocol.max_init_penetration`` set (and ``early_exit``), do not simulate grasps that
        exceed it (they fail regardless); ``frames_run`` 0.
      timings: optional dict; receives (added to existing values) ``compile_s``, ``run_s`` (``init_s`` of it spent
        in init + refill calls), ``blocks`` (block calls), ``inits`` (init calls), ``slot_frames`` (frames simulated summed over slots, idle ones included) and
        ``grasp_frames`` (sum of ``frames_run``).
    Returns:
      dict of host NumPy arrays over the B rows, in input order:
        ``success`` (B,) bool: all 6 phases passed, finite, and within ``max_init_penetration`` when set.
        ``displacement`` (B, 6) m per push phase (+x, -x, +y, -y, +z, -z); inf where non-finite, NaN where not run.
        ``direction_ok`` (B, 6) bool: ``displacement < max_displacement``; False where not run.
        ``init_penetration`` (B,) m.  ``settle_displacement`` (B,) m (NaN if not run).
        ``targets`` (B, 30) PD targets after the squeeze, simulator convention (as ``run_batch_mjx_multi``).
        ``finite`` (B,) bool: the object origin stayed finite over the frames run and the qpos is finite at the end.
        ``frames_run`` (B,) int64: frames simulated for the grasp (``num_frames`` for passed grasps).
    Raises:
      ValueError: q30 not (B, 30) or not finite, obj_idx of another length or out of range, slots not a positive
        multiple of the device count, block_frames not dividing settle_frames and phase_frames.
    """
    q = _check_q30(q30)
    oi = np.asarray(obj_idx, np.int64).reshape(-1)
    if len(oi) != len(q):
        raise ValueError(f"obj_idx: expected {len(q)} entries (one per grasp), got {len(oi)}")
    if len(oi) and (oi.min() < 0 or oi.max() >= len(program.scenes)):
        raise ValueError(f"obj_idx: expected values in 0..{len(program.scenes) - 1}, got {oi.min()}..{oi.max()}")
    nd = program.num_devices
    if int(slots) != slots or slots < 1 or slots % nd:
        raise ValueError(f"slots: expected a positive multiple of the device count ({nd}), got {slots!r}")
    slots = int(slots)
    pr = program.static.protocol
    bf = _check_block_frames(pr, block_frames)
    out = _empty_result(len(q))
    stats = {"compile_s": 0.0, "run_s": 0.0, "init_s": 0.0, "blocks": 0, "inits": 0, "slot_frames": 0,
             "grasp_frames": 0}
    if len(q):
        with precision(pr):
            t0 = time.perf_counter()
            progs = _compiled_stream(program, slots, bf)
            stats["compile_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            _stream(program, progs, oi, q, slots, bf, early_exit, early_exit and skip_penetrating, out, stats)
            stats["run_s"] = time.perf_counter() - t0
        stats["grasp_frames"] = int(out["frames_run"].sum())
    if timings is not None:
        for k, v in stats.items():
            timings[k] = timings.get(k, 0) + v
    return out


def _stream(program: MjxProgram, progs: _StreamPrograms, oi: np.ndarray, q: np.ndarray, S: int, bf: int,
            early_exit: bool, skip_penetrating: bool, out: dict, stats: dict) -> None:
    """The host loop of ``run_stream_mjx``: fills ``out`` (see its Returns) and the block / init counts of ``stats``."""
    pr = program.static.protocol
    B, settle, phase = len(q), int(pr.settle_frames), int(pr.phase_frames)
    sh = program.sharding()
    put = jnp.asarray if sh is None else (lambda a: jax.device_put(a, sh))
    args = (program.mx, program.obj_leaves, program.hand, program.objs)
    dt = _float(pr)
    lim = pr.max_init_penetration
    row = np.full(S, -1)  # input row each slot holds
    live = np.zeros(S, bool)  # the slot holds an unfinished grasp
    frame = np.zeros(S, np.int64)  # host mirror of state.frame
    origin = np.zeros((S, 3))  # object origin at frame 0
    start = np.zeros((S, 3))  # object origin at the start of the current phase
    state, nxt = None, 0
    while True:
        while nxt < B and not live.all():  # refill free slots (again if skipped grasps freed some)
            free = np.flatnonzero(~live)[:B - nxt]
            rows = np.arange(nxt, nxt + len(free))
            nxt += len(free)
            new_idx, new_q = np.full(S, oi[rows[0]], np.int32), np.repeat(q[rows[:1]], S, axis=0)
            new_idx[free], new_q[free] = oi[rows], q[rows]
            t0 = time.perf_counter()
            fresh, pen, tg, p0 = progs.init(*args, put(new_idx), put(new_q.astype(dt)))
            if state is None:
                state = fresh
            else:
                mask = np.zeros(S, bool)
                mask[free] = True
                state = progs.refill(state, fresh, put(mask))
            pen = np.asarray(pen, np.float64)[free]
            jax.block_until_ready(state)
            stats["inits"] += 1
            stats["init_s"] += time.perf_counter() - t0
            out["init_penetration"][rows] = pen
            out["targets"][rows] = np.asarray(tg, np.float64)[free]
            p0 = np.asarray(p0, np.float64)[free]
            row[free], live[free], frame[free], origin[free], start[free] = rows, True, 0, p0, p0
            if settle == 0:
                out["settle_displacement"][rows] = 0.0
            if skip_penetrating and lim is not None:
                bad = pen > lim
                live[free[bad]] = False
                out["finite"][rows[bad]] = np.all(np.isfinite(p0[bad]), axis=1)
        if not live.any():
            return
        state, pos, qfin = progs.block(*args, state)
        pos, qfin = np.asarray(pos, np.float64), np.asarray(qfin)
        pfin = np.asarray(state.pos_finite)
        stats["blocks"] += 1
        stats["slot_frames"] += S * bf
        frame[live] += bf
        at_settle = live & (frame == settle)
        if at_settle.any():
            out["settle_displacement"][row[at_settle]] = np.linalg.norm(pos - origin, axis=-1)[at_settle]
            start[at_settle] = pos[at_settle]
        ends = np.flatnonzero(live & (frame > settle) & ((frame - settle) % phase == 0))
        if not len(ends):
            continue
        r, k = row[ends], (frame[ends] - settle) // phase - 1
        d = np.linalg.norm(pos[ends] - start[ends], axis=-1)
        d = np.where(np.isfinite(d), d, np.inf)
        ok = d < pr.max_displacement
        out["displacement"][r, k], out["direction_ok"][r, k] = d, ok
        start[ends] = pos[ends]
        fin = pfin[ends] & qfin[ends]
        done = (k == N_PHASES - 1) | (early_exit & (~ok | ~pfin[ends]))  # a failed phase / NaN can't be undone
        r, e, fin = r[done], ends[done], fin[done]
        passed = out["direction_ok"][r].all(axis=1) & fin
        if lim is not None:
            passed &= out["init_penetration"][r] <= lim
        out["success"][r], out["finite"][r], out["frames_run"][r] = passed, fin, frame[e]
        live[e] = False
