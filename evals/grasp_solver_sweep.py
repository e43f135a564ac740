"""Which simulation settings the grasp test can afford: C MuJoCo verdicts under cheaper solver settings vs a reference.

The MJX cost of one grasp test is (frames x substeps) steps, each running up to ``iterations`` Newton iterations with
up to ``ls_iterations`` line-search steps (a vmapped batch runs the slowest grasp's count). This script measures, on
the fixed grasp set of ``evals/bench_grasp_eval.py`` (same object, seed and perturbation levels), how often the
verdict under a cheaper setting equals the verdict under the reference setting (the first one), and each setting's
success rate and C MuJoCo time. A setting is written ``substeps:iterations:ls_iterations``; ``solref``'s time
constant is kept at ``max(protocol solref, 2 x timestep)`` (MuJoCo's own safety clamp).

  python evals/grasp_solver_sweep.py --n 64 --settings 20:20:10,10:20:10,5:20:10,10:20:4,10:8:4
  python evals/grasp_solver_sweep.py --n 64 --settings 10:20:10,20:20:10 --out docs/results/grasp_solver_sweep.json
  python evals/grasp_solver_sweep.py --dataset assets/grasps_small/grasps.npz --per-object 24 --settings 10:20:4,4:20:4

``--dataset``: the grasps are instead the first ``--per-object`` candidates (passing and failing) of each object of a
synthesized dataset (``--objects``, default all of its objects), each tested against its own library object.

Results (``--out``): {machine, command, date, n, grasps, rows: [{protocol, substeps, iterations, ls_iterations, success,
agree_with_reference, seconds, held_below_1cm, moved_over_3cm, flips_hold_vs_release}]}: the last three are fractions of
the grasps whose largest per-phase object displacement is below 1 cm, above 3 cm, and whose verdict differs from the
reference's with the object held (< 1 cm) under one setting and moved over 3 cm under the other.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def parse_setting(text: str) -> tuple[int, int, int]:
    """``"substeps:iterations:ls_iterations"`` -> ints (each >= 1)."""
    try:
        s, it, ls = (int(x) for x in text.split(":"))
    except ValueError:
        raise SystemExit(f"--settings: expected substeps:iterations:ls_iterations such as 10:20:10, got {text!r}")
    if min(s, it, ls) < 1:
        raise SystemExit(f"--settings: every number must be >= 1, got {text!r}")
    return s, it, ls


def protocol_with(base, substeps: int, iterations: int, ls_iterations: int):
    """``base`` with the given solver settings; the contact time constant is kept >= 2 timesteps."""
    pr = dataclasses.replace(base, substeps=substeps, iterations=iterations, ls_iterations=ls_iterations)
    tc = max(base.solref[0], 2.0 * pr.timestep)
    return dataclasses.replace(pr, solref=(tc, base.solref[1]))


def dataset_sets(path: str, objects: str | None, per_object: int) -> list:
    """[(SimObject, qpos33 (N, 33))]: the first ``per_object`` candidates of each object of a grasp dataset."""
    from sdjax.data import grasp_dataset as gd
    from sdjax.data.objects import get_object

    ds = gd.load_grasp_dataset(path)
    names = np.asarray(ds.object_name)
    wanted = objects.split(",") if objects else list(dict.fromkeys(names.tolist()))
    sets = []
    for name in wanted:
        rows = np.where(names == name)[0][:per_object]
        if not len(rows):
            raise SystemExit(f"--objects: {name!r} is not in {path} (it has {sorted(set(names.tolist()))})")
        sets.append((get_object(name), np.asarray(ds.qpos)[rows]))
    return sets


def main(argv=None) -> int:
    from bench_grasp_eval import grasp_set, make_object

    from sdjax import results
    from sdjax.robots import load_hand
    from sdjax.sim import evaluate_grasps, get_protocol

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=32, help="grasps in the set (bench_grasp_eval's construction)")
    p.add_argument("--settings", default="10:20:10,5:20:10,10:20:4",
                   help="comma-separated substeps:iterations:ls_iterations; the first is the reference")
    p.add_argument("--protocols", default="scenediffuser,strict", help="comma-separated protocol presets")
    p.add_argument("--workers", type=int, default=2, help="C MuJoCo processes")
    p.add_argument("--seed", type=int, default=0, help="grasp-set seed")
    p.add_argument("--dataset", default=None, help="test this dataset's candidates instead of the bench set")
    p.add_argument("--objects", default=None, help="comma-separated objects of --dataset (default: all)")
    p.add_argument("--per-object", type=int, default=16, help="candidates per object of --dataset")
    p.add_argument("--out", default=None, help="optional JSON results file")
    a = p.parse_args(argv)
    settings = [parse_setting(x) for x in a.settings.split(",") if x]
    hand = load_hand("shadowhand")
    if a.dataset:
        sets = dataset_sets(a.dataset, a.objects, a.per_object)
    else:
        obj, half_width = make_object("cylinder_large", 0.625)
        sets = [(obj, grasp_set(hand, obj, half_width, a.n, a.seed)[0])]
    n = sum(len(g) for _, g in sets)
    rows = []
    for name in a.protocols.split(","):
        ref = None
        for s, it, ls in settings:
            pr = protocol_with(get_protocol(name), s, it, ls)
            t = time.perf_counter()
            vs = [evaluate_grasps(hand, obj, g, protocol=pr, workers=a.workers) for obj, g in sets]
            success = np.concatenate([v.success for v in vs])
            # the largest per-phase displacement of the object (m; a non-finite rollout counts as 1 m)
            disp = np.nan_to_num(np.concatenate([v.displacement for v in vs]), nan=1.0, posinf=1.0).max(1)
            if ref is None:
                ref, ref_disp = success, disp
            flips = success != ref
            row = dict(protocol=name, substeps=s, iterations=it, ls_iterations=ls, timestep=pr.timestep,
                       solref_timeconst=pr.solref[0], success=float(success.mean()),
                       agree_with_reference=float(np.mean(success == ref)), seconds=time.perf_counter() - t,
                       held_below_1cm=float(np.mean(disp < 0.01)), moved_over_3cm=float(np.mean(disp > 0.03)),
                       # verdicts that differ from the reference's with the object held (< 1 cm) under one setting
                       # and moved far (> 3 cm) under the other: the grasp holds or lets go, not a threshold case
                       flips_hold_vs_release=float(np.mean(flips & (np.minimum(disp, ref_disp) < 0.01)
                                                           & (np.maximum(disp, ref_disp) > 0.03))))
            rows.append(row)
            if a.out:  # after every row, so a run cut off by a time limit keeps the rows it finished
                results.write_json(a.out, results.stamp({"n": n, "reference": a.settings.split(",")[0], "rows": rows,
                                                         "grasps": a.dataset or "bench_grasp_eval set"}))
            print(f"{name}: substeps {s:2d} iterations {it:2d} ls {ls:2d}: success {row['success']:.3f}, verdicts "
                  f"equal to the reference {row['agree_with_reference']:.3f} ({row['seconds']:.1f} s)", flush=True)
    if a.out:
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
