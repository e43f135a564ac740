"""Benchmark: the grasp test with and without early exit on synthesized candidates (the shipped small dataset).

Early exit stops a test at its first failed load phase, which decides the verdict. On synthesized candidates most
failures happen in the first push, so the filter of ``sdjax-synth`` simulates far fewer frames. This script runs the
same candidates through the full test and the early-exit test, checks that every verdict is the same, and reports
the frames simulated and the wall time of both.

* ``--backend mujoco``: C MuJoCo, ``--workers`` processes (``sdjax.sim.evaluate_grasps(..., early_exit=True)``).
* ``--backend mjx``: the batched MJX test against the slot-refilling stream (``sdjax.sim._mjx_stream``), ``--slots``
  slots; compile time apart. The two are different XLA programs, so borderline grasps may flip (float rounding in a
  chaotic contact rollout); the agreement is recorded.

Writes ``early_exit[machine/backend]`` into ``--out`` (default ``docs/results/bench_grasp_eval.json``).

    python evals/bench_early_exit.py --per-object 24                 # cpu, C MuJoCo
    python evals/bench_early_exit.py --backend mjx --per-object 512 --slots 1024   # GPU
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sdjax.results import RESULTS_DIR, command_line, machine_name, read_json, today, write_json

OBJECTS = ("ycb+tuna_fish_can", "contactdb+cube_medium", "ycb+gelatin_box")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="assets/grasps_small/grasps.npz", help="candidates (all rows are tested)")
    p.add_argument("--objects", nargs="*", default=list(OBJECTS), help="objects of the dataset to use")
    p.add_argument("--per-object", type=int, default=24, help="candidates per object (tiled when fewer)")
    p.add_argument("--backend", choices=("mujoco", "mjx"), default="mujoco")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--slots", type=int, default=256, help="MJX stream slots (and the batched test's batch)")
    p.add_argument("--out", default=str(RESULTS_DIR / "bench_grasp_eval.json"))
    a = p.parse_args(argv)

    from sdjax.data import grasp_dataset as gd
    from sdjax.data.objects import get_object
    from sdjax.robots import load_hand

    ds = gd.load_grasp_dataset(a.dataset)
    hand = load_hand("shadowhand")
    tot = {"full_s": 0.0, "early_s": 0.0, "full_frames": 0, "early_frames": 0, "grasps": 0, "passed": 0,
           "compile_s": 0.0}
    first_fail = np.zeros(7, int)
    for name in a.objects:
        rows = np.where(np.asarray(ds.object_name) == name)[0]
        if not len(rows):
            raise SystemExit(f"{name}: not in {a.dataset}")
        q = ds.qpos[np.resize(rows, a.per_object)]
        obj = get_object(name)
        full, early, frames, t_full, t_early, comp = _run(a, hand, obj, q)
        agree = full.success == early.success
        if a.backend == "mujoco" and not agree.all():  # C MuJoCo is deterministic: the early exit must change nothing
            raise SystemExit(f"{name}: early-exit verdicts differ from the full test's")
        tot["agree"] = tot.get("agree", 0) + int(agree.sum())  # MJX: two XLA programs, equal up to float rounding
        f = np.where(full.direction_ok.all(1), 6, np.argmin(full.direction_ok, axis=1))
        first_fail += np.bincount(f, minlength=7)
        tot["full_s"] += t_full
        tot["early_s"] += t_early
        tot["compile_s"] += comp
        tot["full_frames"] += 500 * len(q)
        tot["early_frames"] += int(frames.sum())
        tot["grasps"] += len(q)
        tot["passed"] += int(full.success.sum())
        print(f"{name}: {int(full.success.sum())}/{len(q)} pass, frames {frames.mean():.0f}/500 per grasp, "
              f"full {t_full:.1f} s, early exit {t_early:.1f} s")
    machine = machine_name()
    rec = dict(backend=a.backend, grasps=tot["grasps"], passed=tot["passed"],
               frames_per_grasp_full=tot["full_frames"] / tot["grasps"],
               frames_per_grasp_early=tot["early_frames"] / tot["grasps"], full_s=tot["full_s"],
               early_s=tot["early_s"], speedup=tot["full_s"] / max(tot["early_s"], 1e-9),
               tests_per_s_full=tot["grasps"] / tot["full_s"], tests_per_s_early=tot["grasps"] / tot["early_s"],
               first_failed_phase=first_fail[:6].tolist(), passes=int(first_fail[6]), objects=list(a.objects),
               per_object=a.per_object, dataset=a.dataset, verdict_agreement=tot["agree"] / tot["grasps"],
               command=command_line(), date=today(),
               **({"workers": a.workers} if a.backend == "mujoco" else {"slots": a.slots,
                                                                        "compile_s": tot["compile_s"]}))
    print(f"{machine} {a.backend}: {rec['frames_per_grasp_early']:.0f} of 500 frames per grasp with early exit, "
          f"{rec['tests_per_s_full']:.2f} -> {rec['tests_per_s_early']:.2f} grasp tests/s ({rec['speedup']:.2f}x); "
          f"first failed phase counts {rec['first_failed_phase']}, passes {rec['passes']}")
    out = read_json(a.out, default={}) or {}
    out.setdefault("early_exit", {})[f"{machine}/{a.backend}"] = rec
    write_json(a.out, out)
    print(f"wrote {a.out}")
    return 0


def _run(a, hand, obj, q):
    """(full verdicts, early verdicts, frames per grasp (G,), full s, early s, compile s)."""
    from sdjax.sim import evaluate_grasps

    if a.backend == "mujoco":
        t0 = time.perf_counter()
        full = evaluate_grasps(hand, obj, q, workers=a.workers)
        t1 = time.perf_counter()
        early = evaluate_grasps(hand, obj, q, workers=a.workers, early_exit=True)
        t2 = time.perf_counter()
        ran = np.isfinite(early.displacement)
        frames = 200 + 50 * ran.sum(1)
        return full, early, frames, t1 - t0, t2 - t1, 0.0
    return _run_mjx(a, hand, obj, q)


def _run_mjx(a, hand, obj, q):
    from sdjax.sim import build_grasp_scene, shared_padding, verdicts_from_trajectories
    from sdjax.sim._common import qpos33_to_sim
    from sdjax.sim._evaluate import GraspVerdicts
    from sdjax.sim._mjx_backend import program_for_scenes, run_batch_mjx_multi
    from sdjax.sim._mjx_stream import run_stream_mjx

    scene = build_grasp_scene(hand, obj, "scenediffuser", padding=shared_padding(obj))
    prog = program_for_scenes([scene])
    q30 = scene.to_sim(qpos33_to_sim(q))
    oi = np.zeros(len(q30), np.int64)
    t: dict = {}
    run_batch_mjx_multi(prog, oi[:1], q30[:1], buckets=(a.slots,), timings=t)  # compile, not timed
    t0 = time.perf_counter()
    pos, pen, tg, fin = run_batch_mjx_multi(prog, oi, q30, buckets=(a.slots,))
    t_full = time.perf_counter() - t0
    full = verdicts_from_trajectories(pos, pen, tg, fin, scene.protocol, "mjx")
    ts: dict = {}
    run_stream_mjx(prog, oi[:1], q30[:1], slots=a.slots, timings=ts)  # compile, not timed
    t0 = time.perf_counter()
    r = run_stream_mjx(prog, oi, q30, slots=a.slots)
    t_early = time.perf_counter() - t0
    early = GraspVerdicts(success=r["success"], displacement=r["displacement"], direction_ok=r["direction_ok"],
                          init_penetration=r["init_penetration"], settle_displacement=r["settle_displacement"],
                          targets=r["targets"], finite=r["finite"], protocol=scene.protocol.name, backend="mjx")
    return full, early, r["frames_run"], t_full, t_early, t.get("compile_s", 0.0) + ts.get("compile_s", 0.0)


if __name__ == "__main__":
    raise SystemExit(main())
