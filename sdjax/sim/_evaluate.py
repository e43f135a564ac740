"""``evaluate_grasps`` (one object) and ``evaluate_grasps_multi`` (many objects, shared MJX programs): the entry points
of the grasp test, with interchangeable backends."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable

import numpy as np

from sdjax.sim._common import qpos33_to_sim
from sdjax.sim._padding import HullPadding, pieces_bucket
from sdjax.sim._protocol import DIRECTION_NAMES, DIRECTIONS, GraspProtocol, get_protocol
from sdjax.sim._scene import GraspScene, build_grasp_scene


@dataclasses.dataclass(frozen=True)
class GraspVerdicts:
    """Per-grasp results of the grasp test (host NumPy arrays, batch B).

    Attributes:
      success: (B,) bool, every direction passed, finite, and (strict) initial penetration within the limit.
      displacement: (B, 6) m, body-origin displacement during each load phase (+x, -x, +y, -y, +z, -z); inf when the
        simulation went non-finite, NaN for phases an early exit did not simulate.
      direction_ok: (B, 6) bool, ``displacement < max_displacement`` (False for phases not simulated).
      init_penetration: (B,) m, deepest initial hand-object contact penetration in the simulator.
      settle_displacement: (B,) m, object origin displacement during the squeeze/settle phase.
      targets: (B, 30) PD targets after the squeeze [root 6, 24 joints in MultiDex order].
      finite: (B,) bool, the simulation stayed finite.
      protocol: name of the protocol.  backend: "mujoco" or "mjx".
    """

    success: np.ndarray
    displacement: np.ndarray
    direction_ok: np.ndarray
    init_penetration: np.ndarray
    settle_displacement: np.ndarray
    targets: np.ndarray
    finite: np.ndarray
    protocol: str
    backend: str


PHASE_LABELS = ("pass", "non-finite", "penetration", "squeeze") + DIRECTION_NAMES
"""What `failure_phases` calls each grasp: passed; the simulation went non-finite; (strict) the initial penetration
exceeded the limit; the object moved at least the pass threshold during the squeeze / settle phase (the grasp fell
apart before any load); otherwise the first load direction that moved it that far."""


def failure_phases(v: GraspVerdicts, max_displacement: float, max_init_penetration: float | None = None,
                   ) -> np.ndarray:
    """(B,) label per grasp from `PHASE_LABELS`, in that order of precedence."""
    B = len(v.success)
    out = np.full(B, "pass", dtype=object)
    failed = ~np.asarray(v.success, bool)
    first = np.argmax(~np.asarray(v.direction_ok, bool), axis=1)  # first phase not passed
    out[failed] = np.asarray(PHASE_LABELS[4:], dtype=object)[first[failed]]
    out[failed & (np.asarray(v.settle_displacement) >= max_displacement)] = "squeeze"
    if max_init_penetration is not None:
        out[failed & (np.asarray(v.init_penetration) > max_init_penetration)] = "penetration"
    out[failed & ~np.asarray(v.finite, bool)] = "non-finite"
    return out


def phase_counts(labels: np.ndarray) -> dict[str, int]:
    """Counts of each `PHASE_LABELS` entry among ``labels`` (all keys present, in order)."""
    labels = np.asarray(labels, dtype=object)
    return {k: int(np.sum(labels == k)) for k in PHASE_LABELS}


def verdicts_from_trajectories(frame_pos: np.ndarray, init_pen: np.ndarray, targets: np.ndarray, finite: np.ndarray,
                               protocol: GraspProtocol, backend: str) -> GraspVerdicts:
    """Pass rule shared by both backends.

    Args:
      frame_pos: (B, num_frames + 1, 3) object origin after each frame (row 0 = initial).
      init_pen: (B,) m.  targets: (B, 30).  finite: (B,) bool.
    """
    pr = protocol
    s = pr.settle_frames
    idx = s + pr.phase_frames * np.arange(len(DIRECTIONS) + 1)
    snap = frame_pos[:, idx]  # (B, 7, 3)
    disp = np.linalg.norm(snap[:, 1:] - snap[:, :-1], axis=-1)
    # NaN positions of a finite run are frames an early exit did not simulate (the phase verdict is then unknown
    # and counts as not passed, displacement NaN); a run that went non-finite is flagged by ``finite`` (inf).
    finite = np.asarray(finite, bool)
    disp = np.where(np.isfinite(disp), disp, np.where(finite[:, None], np.nan, np.inf))
    ok = disp < pr.max_displacement
    success = np.all(ok, axis=1) & finite
    if pr.max_init_penetration is not None:
        success &= np.asarray(init_pen) <= pr.max_init_penetration
    settle = np.linalg.norm(frame_pos[:, s] - frame_pos[:, 0], axis=-1)
    return GraspVerdicts(success=success, displacement=disp, direction_ok=ok, init_penetration=np.asarray(init_pen),
                         settle_displacement=settle, targets=np.asarray(targets), finite=finite, protocol=pr.name,
                         backend=backend)


def evaluate_grasps(hand, obj, qpos33, *, protocol: GraspProtocol | str = "scenediffuser", backend: str = "mujoco",
                    workers: int | None = None, scene: GraspScene | None = None, early_exit: bool = False,
                    **backend_kwargs) -> GraspVerdicts:
    """Physics grasp test of ``qpos33`` grasps of one object.

    Args:
      hand: HandModel-like (see ``sdjax.sim._scene``); ignored when ``scene`` is given.
      obj: SimObject-like, the object at the identity pose in its mesh frame; ignored when ``scene`` is given.
      qpos33: (B, 33) MultiDex qpos [t (3, m), 6-D rotation (first two columns of R), 24 joints (rad)] in the object
        frame.
      protocol: ``GraspProtocol`` or preset name ("scenediffuser", "strict").
      backend: "mujoco" (C MuJoCo, ``workers`` processes) or "mjx" (jit + vmap, sharded over local devices).
      workers: process count for the mujoco backend (default: all CPU cores).
      scene: a prebuilt ``build_grasp_scene`` result to reuse (must match ``protocol``).
      early_exit: (mujoco backend) stop each test at its first failed load phase: same ``success``, fewer frames;
        the phases not simulated get NaN displacement and ``direction_ok`` False.
      backend_kwargs: passed to the mjx backend ``run_batch_mjx`` (``buckets``, ``num_devices``, ``timings``).
    Returns:
      GraspVerdicts.
    Raises:
      ValueError: bad shapes, unknown backend, a scene built for another protocol.
    """
    protocol = get_protocol(protocol)
    if scene is None:
        scene = build_grasp_scene(hand, obj, protocol)
    elif scene.protocol != protocol:
        raise ValueError(f"scene was built for protocol {scene.protocol.name!r}, asked for {protocol.name!r}")
    q30 = scene.to_sim(qpos33_to_sim(qpos33))
    if backend == "mujoco":
        frame_pos, pen, targets, finite = _run_mujoco(scene, q30, workers, early_exit)
    elif backend == "mjx":
        from sdjax.sim._mjx_backend import run_batch_mjx

        frame_pos, pen, targets, finite = run_batch_mjx(scene, q30, **backend_kwargs)
    else:
        raise ValueError(f"backend: expected 'mujoco' or 'mjx', got {backend!r}")
    return verdicts_from_trajectories(frame_pos, pen, scene.from_sim(targets), finite, protocol, backend)


def _run_mujoco(scene: GraspScene, q30: np.ndarray, workers: int | None, early_exit: bool = False):
    """C MuJoCo rollouts of ``q30`` (B, 30) as the arrays ``verdicts_from_trajectories`` takes."""
    from sdjax.sim._mujoco_backend import run_batch, stack_results

    return stack_results(run_batch(scene, q30, workers=workers, early_exit=early_exit), scene.protocol.num_frames)


def agreement_rate(a: GraspVerdicts, b: GraspVerdicts) -> float:
    """Fraction of identical success verdicts between two evaluations of the same grasps."""
    if a.success.shape != b.success.shape:
        raise ValueError(f"verdict shapes differ: {a.success.shape} vs {b.success.shape}")
    return float(np.mean(a.success == b.success)) if a.success.size else float("nan")


def rows_to_sim(scenes, qpos33: np.ndarray, obj_idx: np.ndarray) -> np.ndarray:
    """(B, 30) simulator-convention hand DoF of MultiDex qpos rows ``qpos33`` (B, 33), row b converted by
    ``scenes[obj_idx[b]]`` (a sequence or mapping of ``GraspScene`` s), one conversion per object."""
    oi = np.asarray(obj_idx)
    q30 = np.zeros((len(qpos33), 30))
    for k in set(oi.tolist()):
        rows = np.where(oi == k)[0]
        q30[rows] = scenes[k].to_sim(qpos33_to_sim(qpos33[rows]))
    return q30


def _multi_mujoco(hand, scenes: dict, q: np.ndarray, rows_of: dict, workers: int | None, early_exit: bool,
                  protocol: GraspProtocol, say: Callable[[str], None]) -> GraspVerdicts:
    """C MuJoCo part of ``evaluate_grasps_multi``: every object's grasps queued at once on one process pool
    (``MujocoTestPool``: small chunks, so the cores stay busy across objects and early exits), or in this process
    with ``workers=1``; one stage line per object as its verdicts come in (seconds since the start)."""
    from sdjax.sim._pool import MujocoTestPool

    t0, parts = time.perf_counter(), {}

    def done(k, v):
        parts[k] = v
        pieces = len(scenes[k].obj_mesh_ids)
        say(f"object {scenes[k].object_name} ({pieces} pieces): {len(rows_of[k])} grasps in "
            f"{time.perf_counter() - t0:.1f} s")

    if (workers or os.cpu_count() or 1) <= 1 or len(q) <= 1:
        for k, rows in rows_of.items():
            done(k, evaluate_grasps(hand, None, q[rows], protocol=protocol, scene=scenes[k], backend="mujoco",
                                    workers=1, early_exit=early_exit))
    else:
        with MujocoTestPool(workers) as pool:
            pending = {k: pool.submit(scenes[k], q[rows], early_exit=early_exit) for k, rows in rows_of.items()}
            for k, p in pending.items():
                done(k, p.result())
    if not parts:  # no grasps
        return verdicts_from_trajectories(np.zeros((0, protocol.num_frames + 1, 3)), np.zeros(0), np.zeros((0, 30)),
                                          np.zeros(0, bool), protocol, "mujoco")
    cols = {}
    for f in dataclasses.fields(GraspVerdicts):
        if f.name in ("protocol", "backend"):
            continue
        ref = getattr(next(iter(parts.values())), f.name)
        cols[f.name] = np.zeros((len(q),) + ref.shape[1:], ref.dtype)
        for k, rows in rows_of.items():
            cols[f.name][rows] = getattr(parts[k], f.name)
    return GraspVerdicts(**cols, protocol=protocol.name, backend="mujoco")


def shared_padding(obj, n_verts: int = 64) -> HullPadding:
    """The ``HullPadding`` an object gets when it shares MJX programs with others: its piece count rounded up to
    1, 2, 4, 8 or 16 (objects of one bucket share one program), ``n_verts`` vertices per piece."""
    return HullPadding(n_pieces=pieces_bucket(len(obj.hulls)), n_verts=n_verts)


def stream_slots(n_grasps: int, multiple: int = 1) -> int:
    """Slots of an early-exit MJX stream for ``n_grasps`` grasps: the smallest power of two >= a third of them (a
    stream with as many slots as grasps is no faster than the batched test: every slot holds one grasp to its end),
    rounded up to a multiple of ``multiple`` (the device count)."""
    s = 1 << max(0, math.ceil(math.log2(max(1.0, n_grasps / 3))))
    return int(-(-s // multiple) * multiple)


def evaluate_grasps_multi(hand, objects, qpos33, obj_idx, *, protocol: GraspProtocol | str = "scenediffuser",
                          backend: str = "mjx", workers: int | None = None, n_verts: int = 64,
                          log: Callable[[str], None] | None = None, early_exit: bool = False,
                          slots: int | None = None, padded: bool = True, **backend_kwargs) -> GraspVerdicts:
    """Physics grasp test of grasps of several objects, the MJX backend running all rows of a piece bucket in one batch.

    Every object is padded with ``shared_padding`` (its collision pieces grown by at most 0.5 mm, see
    ``sdjax.sim._padding``), so objects whose piece counts fall in one bucket share a compiled program and a batch;
    the C MuJoCo backend simulates the same padded scenes (one process pool for all objects), so both backends still
    see the same geometry.

    Args:
      hand: HandModel-like.
      objects: sequence of SimObject-like objects.
      qpos33: (B, 33) MultiDex qpos in each row's object frame.
      obj_idx: (B,) int, row -> index into ``objects``.
      protocol, backend, workers: as in ``evaluate_grasps``.
      n_verts: vertices per padded piece.
      log: optional, called with one line per stage (MJX: the piece buckets and their row counts, the compile of
        all bucket programs, each bucket's run; C MuJoCo: each object's run), each with its seconds, so a long
        evaluation (or one cut off by a time limit) shows where its time went.
      early_exit: stop each grasp at its first failed load phase; ``success``, ``init_penetration`` and
        ``targets`` are unchanged, the phases not simulated have ``displacement`` NaN and ``direction_ok`` False.
        C MuJoCo: ``run_one(..., early_exit=True)``, the same verdicts bit for bit. MJX: the streaming test
        (``sdjax.sim._mjx_stream.run_stream_mjx``, a fixed batch of ``slots`` whose finished grasps are replaced by
        pending ones), another XLA program than the batched test, so verdicts agree as two batch sizes of it do;
        with ``protocol.mjx_impl == "warp"`` (no stream there) every grasp runs the whole protocol.
      slots: MJX with ``early_exit``: simulation slots per piece bucket (default ``stream_slots`` of the bucket's
        grasp count: each slot serves about three grasps).
      padded: False (C MuJoCo only) tests each object's own collision pieces, the geometry ``sdjax-synth --sim
        mujoco`` validated its grasps on; the test is chaotic enough that the 0.5 mm of padding changes verdicts
        (docs/results/grasp_data_robustness*.json).
      backend_kwargs: passed to ``run_batch_mjx_multi`` (``buckets``, ``timings``; with ``early_exit`` only
        ``timings`` and ``num_devices``).
    Returns:
      GraspVerdicts of all B rows, in order.
    Raises:
      ValueError: bad shapes, obj_idx out of range, unknown backend.
    """
    protocol = get_protocol(protocol)
    q = np.asarray(qpos33, np.float64)
    oi = np.asarray(obj_idx, np.int64).reshape(-1)
    if q.ndim != 2 or q.shape[1] != 33 or len(oi) != len(q):
        raise ValueError(f"qpos33 / obj_idx: expected (B, 33) and (B,), got {q.shape} and {oi.shape}")
    if len(oi) and (oi.min() < 0 or oi.max() >= len(objects)):
        raise ValueError(f"obj_idx: expected values in 0..{len(objects) - 1}, got {oi.min()}..{oi.max()}")
    used = sorted(set(oi.tolist()))
    if not padded and backend != "mujoco":
        raise ValueError("padded=False needs backend 'mujoco': MJX batches objects through their shared padding")
    scenes = {k: build_grasp_scene(hand, objects[k], protocol,
                                   padding=shared_padding(objects[k], n_verts) if padded else None) for k in used}
    rows_of = {k: np.where(oi == k)[0] for k in used}
    say = log or (lambda line: None)
    if backend == "mujoco":
        return _multi_mujoco(hand, scenes, q, rows_of, workers, early_exit, protocol, say)
    F = protocol.num_frames
    out_pos, out_pen = np.zeros((len(q), F + 1, 3)), np.zeros(len(q))
    out_tg, out_fin = np.zeros((len(q), 30)), np.zeros(len(q), bool)
    q30 = rows_to_sim(scenes, q, oi)
    streamed = None  # MJX early exit: the stream's per-row verdict fields, filled bucket by bucket
    if backend == "mjx":
        from sdjax.sim._mjx_backend import DEFAULT_BUCKETS, precompile, program_for_scenes, run_batch_mjx_multi

        num_devices = backend_kwargs.pop("num_devices", None)
        by_bucket: dict = {}
        for k in used:
            by_bucket.setdefault(scenes[k].padding, []).append(k)
        jobs = []
        for ks in by_bucket.values():
            rows = np.where(np.isin(oi, ks))[0]
            jobs.append((ks, rows, program_for_scenes([scenes[k] for k in ks], num_devices)))
        say("piece buckets: " + ", ".join(f"{scenes[ks[0]].padding.n_pieces} pieces x {len(rows)} grasps "
                                          f"({len(ks)} objects)" for ks, rows, _ in jobs))
        timings = backend_kwargs.get("timings")
        stream = early_exit and protocol.mjx_impl == "jax"  # the Warp route has no stream: whole rollouts
        if stream:
            from sdjax.sim._mjx_stream import _empty_result, precompile_stream, run_stream_mjx

            nd = jobs[0][2].num_devices if jobs else 1
            n_slots = [int(slots) if slots else stream_slots(len(rows), nd) for _, rows, _ in jobs]
            pre_s = precompile_stream([prog for _, _, prog in jobs], n_slots)
            streamed = _empty_result(len(q))
        else:
            # every piece bucket's program is compiled first, the compiles side by side in threads, so they overlap
            pre_s = precompile([(prog, len(rows)) for _, rows, prog in jobs],
                               buckets=backend_kwargs.get("buckets", DEFAULT_BUCKETS))
        say(f"compiled the {len(jobs)} bucket programs in {pre_s:.1f} s")
        if timings is not None:
            timings["compile_s"] = timings.get("compile_s", 0.0) + pre_s
        for j, (ks, rows, prog) in enumerate(jobs):
            local = np.full(len(objects), -1)
            local[ks] = np.arange(len(ks))
            t0 = time.perf_counter()
            if stream:
                st: dict = {}
                r = run_stream_mjx(prog, local[oi[rows]], q30[rows], slots=n_slots[j], timings=st)
                for name, arr in streamed.items():
                    arr[rows] = r[name]
                if timings is not None:
                    timings["run_s"] = timings.get("run_s", 0.0) + st["run_s"]
                frames = f", {r['frames_run'].mean():.0f} of {F} frames per grasp in {n_slots[j]} slots"
            else:
                out_pos[rows], out_pen[rows], out_tg[rows], out_fin[rows] = run_batch_mjx_multi(
                    prog, local[oi[rows]], q30[rows], **backend_kwargs)
                frames = ""
            say(f"bucket of {scenes[ks[0]].padding.n_pieces} pieces: {len(rows)} grasps in "
                f"{time.perf_counter() - t0:.1f} s{frames}")
    else:
        raise ValueError(f"backend: expected 'mujoco' or 'mjx', got {backend!r}")
    if streamed is not None:
        out_tg = streamed["targets"]
    for k, rows in rows_of.items():  # simulator -> MultiDex joint convention, per object
        out_tg[rows] = scenes[k].from_sim(out_tg[rows])
    if streamed is None:
        return verdicts_from_trajectories(out_pos, out_pen, out_tg, out_fin, protocol, backend)
    return GraspVerdicts(success=streamed["success"], displacement=streamed["displacement"],
                         direction_ok=streamed["direction_ok"], init_penetration=streamed["init_penetration"],
                         settle_displacement=streamed["settle_displacement"], targets=out_tg,
                         finite=streamed["finite"], protocol=protocol.name, backend=backend)
