"""Round-based dataset synthesis over many objects at once: synthesize, physics-filter, save, repeat.

Each round gives every unfinished object a number of new candidates, optimises all of them under one jit
(``synthesize_rows`` over a stack of every object), tests them with protocol ``scenediffuser`` (the filter) and
writes each object's shard. An object is finished once ``per_object`` candidates passed or ``max_candidates`` were
tried.

* **Keys.** Candidate ``c`` of object ``name`` uses ``fold_in(fold_in(object_key(seed, name), c // batch),
  c % batch)``: the same key as row ``c % batch`` of batch ``c // batch`` of the one-object batched scheme, so an
  object's candidate sequence does not depend on the other objects, on the round sizes or on resuming; a run only
  decides how long a prefix of that sequence each object gets.
* **Round sizes.** ``allocation="fixed"`` gives each unfinished object ``round_size`` (default ``batch``)
  candidates a round (the C MuJoCo path; the same candidates and verdicts as testing each object in turn).
  ``"adaptive"`` (the MJX path) gives one piece bucket ``chunk`` rows a round (the MJX batch), shared by what its
  objects still need at their observed pass rates: one compiled physics program per piece bucket, one synthesis
  program, and no padded rows.
* **Physics.** ``sim_backend="mjx"``: every object is padded to its piece bucket (``sdjax.sim.shared_padding``) and
  each bucket's objects share one program; with ``mjx_stream`` (default) the test runs as a slot-refilling stream
  that stops each grasp at its first failed load phase (``sdjax.sim._mjx_stream``; same verdict rule, about 1.5x
  fewer frames on synthesized candidates). The stream programs of every piece bucket with work left are compiled
  before the first round, side by side in threads (``sdjax.sim._mjx_stream.precompile_stream``). ``"mujoco"``:
  the objects' own pieces, C MuJoCo in a process pool, also with the early exit.
* **Strict verdict.** Always C MuJoCo (``strict`` needs float64), in a background ``MujocoTestPool`` while the next
  round runs. With the MJX filter the pool may fall behind the accelerator: rows still untested when the run stops
  keep ``strict_tested = False`` and are submitted again by a resumed run.
* **Resume and time budget.** Shards are rewritten after every round (atomically) and a resumed run continues each
  object from its shard; ``time_budget`` stops starting rounds that would not end in time.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.synth._energy import SynthHand, build_synth_hand, synth_object
from sdjax.synth._optimize import stack_objects, synthesize_rows
from sdjax.synth._pipeline import ObjectShard, PipelineConfig, object_key, settings_hash

__all__ = ["candidate_keys", "synthesize_objects", "shard_complete"]

_PRIOR_PASS = 0.25  # pass-rate guess for an object with no verdicts yet
_MIN_PASS = 0.02  # floor of the pass-rate estimate when sizing a round


def candidate_keys(base: jax.Array, start: int, n: int, block: int) -> jax.Array:
    """Keys of candidates ``start .. start + n - 1`` of one object (see the module docstring), shape (n,)."""
    c = jnp.arange(start, start + n)
    return jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(base, i // block), i % block))(c)


def shard_complete(s: ObjectShard, cfg: PipelineConfig) -> bool:
    """Whether the object needs no more candidates under ``cfg``."""
    return _complete(s.num_validated, len(s.qpos), cfg)


def _complete(n_val: int, n_cand: int, cfg: PipelineConfig) -> bool:
    return n_val >= cfg.per_object or n_cand >= cfg.max_candidates


@dataclasses.dataclass
class _Obj:
    """Host state of one object during a run: its rows so far and its timings."""

    name: str
    cols: dict
    rounds: int = 0
    synth_s: float = 0.0
    sim_s: float = 0.0

    @classmethod
    def start(cls, name: str, shard: ObjectShard | None) -> "_Obj":
        if shard is None:
            z = np.zeros
            return cls(name, dict(qpos=z((0, 33)), energy=z(0), sd=z(0, bool), st=z(0, bool), pen=z(0),
                                  tested=z(0, bool)))
        return cls(name, dict(qpos=shard.qpos, energy=shard.energy, sd=shard.success_scenediffuser,
                              st=shard.success_strict, pen=shard.init_penetration, tested=shard.strict_tested),
                   rounds=shard.batches, synth_s=shard.synth_s, sim_s=shard.sim_s)

    @property
    def n_cand(self) -> int:
        return len(self.cols["qpos"])

    @property
    def n_val(self) -> int:
        return int(self.cols["sd"].sum())

    def complete(self, cfg: PipelineConfig) -> bool:
        return _complete(self.n_val, self.n_cand, cfg)

    def add(self, **rows) -> None:
        for k, v in rows.items():
            self.cols[k] = np.concatenate([self.cols[k], v])

    def shard(self, settings: str) -> ObjectShard:
        c = self.cols
        return ObjectShard(name=self.name, qpos=c["qpos"], energy=c["energy"], success_scenediffuser=c["sd"],
                           success_strict=c["st"], init_penetration=c["pen"], strict_tested=c["tested"],
                           batches=self.rounds, synth_s=self.synth_s, sim_s=self.sim_s, settings=settings)


def _allocate(states: list[_Obj], todo: list[int], buckets: dict, cfg: PipelineConfig,
              reserved: dict[int, int] | None = None) -> dict[int, int]:
    """Candidates per object index for the next round.

    ``fixed``: ``batch`` for every unfinished object. ``adaptive``: one piece bucket per round, the one with the most
    validated grasps still missing, gets exactly ``chunk`` rows, shared among its unfinished objects by what each
    still needs at its observed pass rate (prior 0.25); rows left over go to the objects that need most, as extra
    candidates. ``reserved``: candidates per object already synthesized in a round still being filtered (they count
    against ``max_candidates``).
    """
    reserved = reserved or {}
    left = {i: cfg.max_candidates - states[i].n_cand - reserved.get(i, 0) for i in todo}
    if cfg.allocation == "fixed":
        return {i: min(cfg.round_size or cfg.batch, left[i]) for i in todo}
    missing = lambda i: max(0, cfg.per_object - states[i].n_val)  # noqa: E731
    members = max((m for m in buckets.values() if any(i in left for i in m)),
                  key=lambda m: sum(missing(i) for i in m if i in left))
    ks = [i for i in members if i in left]
    want = {}
    for i in ks:
        s = states[i]
        p = max((s.n_val + 4 * _PRIOR_PASS) / (s.n_cand + 4), _MIN_PASS)
        want[i] = min(left[i], max(1, math.ceil(1.1 * missing(i) / p)))
    total = sum(want.values())
    if total > cfg.chunk:
        want = {i: w * cfg.chunk // total for i, w in want.items()}
    extra = cfg.chunk - sum(want.values())
    for i in sorted(ks, key=lambda i: (-missing(i), i)):
        add = min(extra, left[i] - want[i])
        want[i] += add
        extra -= add
    return {i: w for i, w in want.items() if w > 0}


def pipeline_synth_hand(cfg: PipelineConfig) -> SynthHand:
    """The synthesizer's hand for ``cfg``: ``cfg.hand`` with ``cfg.contact_points_per_link`` surface points per link
    sampled from ``cfg.surface_source``."""
    from sdjax.robots import load_hand

    return build_synth_hand(load_hand(cfg.hand, points_per_link=cfg.contact_points_per_link,
                                      surface_source=cfg.surface_source))


def synthesize_objects(names, hand, cfg: PipelineConfig, *, shards: dict[str, ObjectShard] | None = None,
                       save: Callable[[ObjectShard], None] | None = None, time_budget: float | None = None,
                       on_round: Callable[[dict], None] | None = None, get_object=None,
                       synth_hand: SynthHand | None = None) -> dict[str, ObjectShard]:
    """Synthesize and physics-filter candidates of every object in ``names`` until each is finished.

    Args:
      names: library object names.
      hand: the ``HandModel`` of the physics test.
      cfg: pipeline settings (``sim_backend``, ``allocation``, ``chunk``, ``strict_on``, ...).
      shards: shards to continue from (a resumed run), by name; they must carry ``settings_hash(cfg)``.
      save: called with an object's shard whenever it changed: after each round it took part in or in which its
        strict verdicts came back, and at the end for the verdicts collected last.
      time_budget: seconds; no round is started that is expected to end later (None: no limit).
      on_round: called after each round with {"round", "rows", "validated", "candidates", "finished",
        "round_validated", "round_synth_s", "round_sim_s" (physics without compiles), "pending_strict", "elapsed_s",
        and the run totals "synth_s", "sim_s", "compile_s"}.
      get_object: name -> SimObject (default ``sdjax.data.objects.get_object``).
      synth_hand: a prebuilt ``build_synth_hand`` result.
    Returns:
      {name: ObjectShard} for every name (unfinished ones when the budget ran out).
    """
    from sdjax.sim import MujocoTestPool, build_grasp_scene, get_protocol, shared_padding

    t_start = time.perf_counter()
    names = list(names)
    settings = settings_hash(cfg)
    shards = shards or {}
    for n, s in shards.items():
        if s.settings != settings:
            raise ValueError(f"shard of {n!r} was made with settings {s.settings}, this run has {settings}")
    states = [_Obj.start(n, shards.get(n)) for n in names]
    todo = [i for i, s in enumerate(states) if not s.complete(cfg)]
    backlog = any(len(_strict_candidates(s, cfg)) for s in states)
    if (not todo and not backlog) or (time_budget is not None and time_budget <= 0):
        return {s.name: s.shard(settings) for s in states}  # nothing to do, or (budget 0) assemble only

    if get_object is None:  # the library's objects, loaded side by side (58 SDF grids of a compact bundle: minutes)
        from sdjax.data.objects import get_objects

        objs = get_objects(names)
    else:
        objs = [get_object(n) for n in names]
    sh = synth_hand or pipeline_synth_hand(cfg)
    stack = stack_objects([synth_object(o, n_points=cfg.object_points) for o in objs])
    mjx = cfg.sim_backend == "mjx"
    pads = [shared_padding(o) if mjx else None for o in objs]
    filt = dataclasses.replace(get_protocol(cfg.filter_protocol), mjx_impl=cfg.mjx_impl)
    scenes = {name: [build_grasp_scene(hand, o, p, padding=pad) for o, pad in zip(objs, pads)]
              for name, p in (("scenediffuser", filt), ("strict", get_protocol("strict")))}
    buckets: dict = {}
    for i, pad in enumerate(pads):
        buckets.setdefault(pad if mjx else i, []).append(i)
    programs = {}
    workers = cfg.workers or max(1, (os.cpu_count() or 2) - (1 if mjx else 0))
    pool = MujocoTestPool(workers)
    pending: list = []  # (object index, row indices, PendingVerdicts) of strict tests in flight
    in_flight = {i: set() for i in range(len(names))}
    dirty: set = set()  # objects whose shard changed since it was last saved
    keys = [object_key(cfg.seed, n) for n in names]
    tot = dict(compile_s=0.0, synth_s=0.0, sim_s=0.0)
    if mjx and cfg.mjx_stream and cfg.mjx_impl == "jax":
        # the stream programs of every piece bucket with work left, compiled side by side before the first round
        # (instead of one bucket's compile at the start of each bucket's first round)
        from sdjax.sim._mjx_backend import program_for_scenes
        from sdjax.sim._mjx_stream import precompile_stream

        for key, members in buckets.items():
            if any(i in todo for i in members):
                programs[key] = program_for_scenes([scenes["scenediffuser"][i] for i in members])
        tot["compile_s"] += precompile_stream(list(programs.values()), cfg.chunk)
    round_s = None
    durations: list[float] = []
    rnd = 0
    reserved = {i: 0 for i in range(len(names))}  # candidates of rounds synthesized but not yet filtered
    inflight = None  # the C MuJoCo path: the round whose physics runs on the pool while the next one synthesizes
    t_done = time.perf_counter()  # when the last round's verdicts came in

    def finish(r):
        """Take a started round's verdicts into the object states: shards, strict tests, ``on_round``."""
        nonlocal rnd, round_s, t_done
        alloc, oi, q, e, t_syn = r["alloc"], r["oi"], r["q"], r["e"], r["synth_s"]
        t0 = time.perf_counter()
        if r["jobs"] is None:  # MJX: the filter runs now
            sd, pen, c_s = _filter(q, oi, alloc, buckets, scenes["scenediffuser"], programs, pool, cfg)
        else:
            sd, pen, c_s = _collect_filter(len(q), r["jobs"])
        # physics seconds of the round: the MJX filter's run, or (C MuJoCo) from submission to the last verdict,
        # which overlaps the next round's synthesis
        t_sim = (time.perf_counter() - t0 - c_s) if r["jobs"] is None else time.perf_counter() - r["submitted"]
        tot["compile_s"] += c_s
        tot["synth_s"] += t_syn
        tot["sim_s"] += t_sim
        off = 0
        for i, k in alloc.items():
            sl = slice(off, off + k)
            off += k
            st = states[i]
            st.add(qpos=q[sl], energy=e[sl], sd=sd[sl], st=np.zeros(k, bool), pen=pen[sl], tested=np.zeros(k, bool))
            st.rounds += 1
            st.synth_s += t_syn * k / len(oi)
            st.sim_s += t_sim * k / len(oi)
            reserved[i] -= k
        # --- strict verdicts in the background ---
        _submit_strict(pool, pending, in_flight, alloc, scenes["strict"], states, cfg)
        dirty.update(alloc)
        dirty.update(_collect_strict(pending, in_flight, states, wait=not mjx and not pipelined))
        _save(dirty, states, save, settings)
        rnd += 1
        now = time.perf_counter()
        # a round's expected length: the longest since the first one (which compiles the synthesizer), without
        # physics compiles (the stream filter compiles every bucket before round 1, the batched one compiles a
        # bucket in its first round); pipelined, the time between two rounds' verdicts
        wall = now - t_done - c_s
        durations.append(wall)
        round_s = max(durations[1:]) if len(durations) > 1 else durations[0]
        t_done = now
        if on_round is not None:
            on_round(dict(round=rnd, rows=len(oi), validated=sum(x.n_val for x in states),
                          candidates=sum(x.n_cand for x in states), finished=len(names) - len(unfinished()),
                          round_validated=int(sd.sum()), round_synth_s=t_syn, round_sim_s=t_sim, round_wall_s=wall,
                          pending_strict=sum(len(p[1]) for p in pending),
                          elapsed_s=time.perf_counter() - t_start, **tot))

    def unfinished():
        return [i for i in range(len(states))
                if not _complete(states[i].n_val, states[i].n_cand + reserved[i], cfg)]

    pipelined = not mjx and cfg.pipeline
    try:
        while todo or inflight is not None:
            elapsed = time.perf_counter() - t_start
            started = None
            # (a budget of 0 starts no round: the shards are only assembled)
            if todo and not (time_budget is not None and elapsed + (round_s or 0.0) > time_budget):
                alloc = _allocate(states, todo, buckets, cfg, reserved)
                # --- synthesis: all rows of the round, in calls of a fixed row count (one compile) ---
                oi = np.concatenate([np.full(k, i) for i, k in alloc.items()]).astype(np.int32)
                ks = jnp.concatenate([candidate_keys(keys[i], states[i].n_cand + reserved[i], k, cfg.batch)
                                      for i, k in alloc.items()])
                t0 = time.perf_counter()
                q, e = _synth_in_calls(sh, stack, oi, ks, cfg)
                started = dict(alloc=alloc, oi=oi, q=q, e=e, synth_s=time.perf_counter() - t0, jobs=None)
                for i, k in alloc.items():
                    reserved[i] += k
                if not mjx:  # queued now; collected after the next round's synthesis
                    started["jobs"] = _submit_filter(q, oi, alloc, scenes["scenediffuser"], pool)
                    started["submitted"] = time.perf_counter()
            if inflight is not None:
                finish(inflight)
                inflight = None
            if started is None:
                break
            if pipelined:
                inflight = started
            else:
                finish(started)
            todo = unfinished()
        # rows no round has submitted yet (a resumed run's backlog), then wait for what the budget allows
        _submit_strict(pool, pending, in_flight, range(len(states)), scenes["strict"], states, cfg)
        deadline = None if time_budget is None else t_start + time_budget
        dirty.update(_collect_strict(pending, in_flight, states, wait=True, deadline=deadline))
    finally:
        pool.close(kill=True)  # what is still running past the budget is dropped (and resumed later)
    _save(dirty, states, save, settings)
    return {s.name: s.shard(settings) for s in states}


def _save(dirty: set, states: list[_Obj], save, settings: str) -> None:
    """Hand the shards of the objects changed since their last save to ``save``; ``dirty`` is emptied."""
    if save is not None:
        for i in sorted(dirty):
            save(states[i].shard(settings))
    dirty.clear()


def _strict_candidates(s: _Obj, cfg: PipelineConfig) -> np.ndarray:
    """Rows of an object still waiting for a strict verdict."""
    c = s.cols
    want = np.all(np.isfinite(c["qpos"]), axis=1) if cfg.strict_on == "all" else c["sd"]
    return np.where(want & ~c["tested"])[0]


def _submit_strict(pool, pending, in_flight, objects, scenes, states, cfg) -> None:
    """Queue the strict tests of ``objects`` ' rows that wait for one and are not in flight yet."""
    for i in objects:
        rows = np.array([r for r in _strict_candidates(states[i], cfg) if r not in in_flight[i]], np.int64)
        if len(rows):
            pending.append((i, rows, pool.submit(scenes[i], states[i].cols["qpos"][rows], early_exit=True)))
            in_flight[i].update(rows.tolist())


def _collect_strict(pending, in_flight, states, *, wait: bool, deadline: float | None = None) -> set:
    """Take the finished strict tests into the object states (waiting first when ``wait``, until ``deadline``);
    returns the indices of the objects updated."""
    keep, updated = [], set()
    for i, rows, p in pending:
        if wait and (deadline is None or time.perf_counter() < deadline):
            p.wait(None if deadline is None else max(0.0, deadline - time.perf_counter()))
        if p.done():
            v = p.result()
            states[i].cols["st"][rows] = v.success
            states[i].cols["tested"][rows] = True
            in_flight[i].difference_update(rows.tolist())
            updated.add(i)
        else:
            keep.append((i, rows, p))
    pending[:] = keep
    return updated


def _synth_in_calls(sh, stack, oi, keys, cfg):
    """``synthesize_rows`` over all rows in calls of a fixed row count (``batch`` for the fixed allocation, else
    ``chunk``; the last call padded): host qpos (B, 33), energy (B,). The call size stays fixed even for a round of
    a few rows: XLA's vectorised code depends on it, and the annealing's accept/reject steps amplify that float
    rounding into different grasps (calls of the next power of two moved qpos by up to 0.08), so a fixed size is
    what makes a candidate independent of the round it falls in (``test_round_size_runs_the_same_candidates``)."""
    n = len(oi)
    c = cfg.batch if cfg.allocation == "fixed" else cfg.chunk
    qs, es = [], []
    for a in range(0, n, c):
        m = min(c, n - a)
        pad = np.concatenate([np.arange(a, a + m), np.full(c - m, a)])
        r = synthesize_rows(sh, stack, jnp.asarray(oi[pad]), keys[pad], cfg.synth, cfg.weights)
        qs.append(np.asarray(r.qpos, np.float64)[:m])
        es.append(np.asarray(r.energy, np.float64)[:m])
    return np.concatenate(qs), np.concatenate(es)


def _submit_filter(q, oi, alloc, scenes, pool) -> list:
    """Queue the C MuJoCo filter tests of a round's rows on ``pool``: [(rows, PendingVerdicts)] per object."""
    ok = np.all(np.isfinite(q), axis=1)
    jobs = [np.where(ok & (oi == i))[0] for i in alloc]
    return [(r, pool.submit(scenes[i], q[r], early_exit=True)) for i, r in zip(alloc, jobs) if len(r)]


def _collect_filter(n: int, jobs: list):
    """Wait for ``_submit_filter``'s tests: success (n,), initial penetration (n,), compile s (0)."""
    sd, pen = np.zeros(n, bool), np.full(n, np.nan)
    for r, p in jobs:
        v = p.result()
        sd[r], pen[r] = v.success, v.init_penetration
    return sd, pen, 0.0


def _filter(q, oi, alloc, buckets, scenes, programs, pool, cfg):
    """Protocol-``scenediffuser`` verdicts of the round's rows: success (B,), initial penetration (B,), compile s."""
    from sdjax.sim import verdicts_from_trajectories
    from sdjax.sim._evaluate import rows_to_sim

    B = len(q)
    sd, pen = np.zeros(B, bool), np.full(B, np.nan)
    ok = np.all(np.isfinite(q), axis=1)
    compile_s = 0.0
    if cfg.sim_backend == "mujoco":
        return _collect_filter(B, _submit_filter(q, oi, alloc, scenes, pool))
    from sdjax.sim._mjx_backend import program_for_scenes, run_batch_mjx_multi

    for key, members in buckets.items():
        rows = np.where(ok & np.isin(oi, members))[0]
        if not len(rows):
            continue
        if key not in programs:
            programs[key] = program_for_scenes([scenes[i] for i in members])
        local = np.full(len(scenes), -1)
        local[members] = np.arange(len(members))
        q30 = rows_to_sim(scenes, q[rows], oi[rows])
        t = {}
        if cfg.mjx_stream and cfg.mjx_impl == "jax":  # early exit: a finished slot takes the next grasp
            from sdjax.sim._mjx_stream import run_stream_mjx

            r = run_stream_mjx(programs[key], local[oi[rows]], q30, slots=cfg.chunk, timings=t)
            sd[rows], pen[rows] = r["success"], r["init_penetration"]
        else:
            pos, p0, tg, fin = run_batch_mjx_multi(programs[key], local[oi[rows]], q30, buckets=(cfg.chunk,),
                                                   timings=t)
            v = verdicts_from_trajectories(pos, p0, tg, fin, scenes[members[0]].protocol, "mjx")
            sd[rows], pen[rows] = v.success, v.init_penetration
        compile_s += t.get("compile_s", 0.0)
    return sd, pen, compile_s
