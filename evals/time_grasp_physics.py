"""How long the C MuJoCo physics test of one evaluation's grasps takes, stage by stage.

Reads a grasps file written by ``sdjax-eval --exp grasp_multidex --save-grasps`` (qpos (G, 33), object_name,
setting, success), keeps the rows of ``--setting`` (default ``with_guidance``: the 640 guided grasps of the
headline), and tests them with protocol ``--protocol`` on ``--workers`` C MuJoCo processes, timing separately:

* ``load_s``: the objects (``sdjax.data.objects.get_objects``, cached SDF grids and hulls);
* ``scenes_s``: compiling one grasp-test scene per object (padded as ``sdjax-eval`` pads them);
* ``pool_start_s``: spawning the worker processes (one trivial task each);
* ``run_s``: every test, queued on the started pool (``early_exit`` as in ``sdjax-eval``);

and checks the verdicts against the file's ``success`` column (same protocol and geometry: they should agree up to
the chaos of marginal grasps under another CPU's float rounding). Appends a run to ``--out`` (default
docs/results/grasp_physics_timing.json, a list): [{machine, grasps, setting, protocol, workers, early_exit, load_s,
scenes_s, pool_start_s, run_s, total_s, grasp_tests_per_s, success, success_in_file, agreement, command, date}].

  python evals/time_grasp_physics.py runs/grasps_eval.npz --workers 16 --machine h100
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("grasps", help="npz written by sdjax-eval --save-grasps (qpos, object_name, setting, success)")
    p.add_argument("--setting", default="with_guidance",
                   help="rows of this `setting` value (e.g. with_guidance, without_guidance); `all` keeps every row")
    p.add_argument("--protocol", default="scenediffuser", help="grasp-test protocol (preset or PRESET:FIELD=VALUE)")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--no-early-exit", action="store_true", help="run every test to the protocol's end")
    p.add_argument("--unpadded", action="store_true", help="the objects' own pieces (sdjax-eval pads by default)")
    p.add_argument("--limit", type=int, default=None, help="test only the first N kept rows (a quick check)")
    p.add_argument("--machine", default=None, help="machine name recorded with the run (default: cpu, or the GPU "
                   "JAX sees: h100, h200)")
    p.add_argument("--out", default=str(ROOT / "docs/results/grasp_physics_timing.json"), help="JSON to append to")
    args = p.parse_args(argv)

    from sdjax import results
    from sdjax.data.objects import get_objects
    from sdjax.robots import load_hand
    from sdjax.sim import MujocoTestPool, build_grasp_scene, get_protocol, shared_padding

    f = np.load(args.grasps, allow_pickle=False)
    missing = [k for k in ("qpos", "object_name") if k not in f.files]
    if missing:
        raise SystemExit(f"{args.grasps}: missing {missing}; expected a file written by sdjax-eval --save-grasps")
    keep = np.ones(len(f["qpos"]), bool)
    if args.setting != "all":
        if "setting" not in f.files:
            raise SystemExit(f"{args.grasps} has no `setting` column; pass --setting all")
        keep = f["setting"] == args.setting
        if not keep.any():
            raise SystemExit(f"no rows with setting {args.setting!r}; the file has {sorted(set(f['setting']))}")
    rows = np.where(keep)[0][: args.limit]
    qpos, names = f["qpos"][rows], f["object_name"][rows]
    stored = f["success"][rows] if "success" in f.files else None
    workers = args.workers or os.cpu_count() or 1
    protocol = get_protocol(args.protocol)
    early = not args.no_early_exit

    hand = load_hand("shadowhand")
    objs = sorted(set(names.tolist()))
    t0 = time.perf_counter()
    sim_objs = get_objects(objs)
    t1 = time.perf_counter()
    scenes = [build_grasp_scene(hand, o, protocol, padding=None if args.unpadded else shared_padding(o))
              for o in sim_objs]
    t2 = time.perf_counter()
    with MujocoTestPool(workers) as pool:
        started = pool.start()
        t3 = time.perf_counter()
        rows_of = [np.flatnonzero(names == n) for n in objs]
        pending = [(r, pool.submit(sc, qpos[r], early_exit=early)) for r, sc in zip(rows_of, scenes)]
        success = np.zeros(len(qpos), bool)
        for r, pv in pending:
            success[r] = pv.result().success
        t4 = time.perf_counter()
    run = dict(machine=args.machine or results.machine_name(), grasps=int(len(qpos)), objects=len(objs), setting=args.setting,
               protocol=protocol.name, workers=int(workers), workers_started=started, early_exit=early,
               padded=not args.unpadded, load_s=t1 - t0, scenes_s=t2 - t1, pool_start_s=t3 - t2, run_s=t4 - t3,
               total_s=t4 - t0, grasp_tests_per_s=len(qpos) / (t4 - t3), success=float(success.mean()),
               source=str(args.grasps))
    run = results.stamp(run)
    same_protocol = "protocol" in f.files and str(f["protocol"]) == protocol.name
    if stored is not None and same_protocol:  # the file's verdicts are of its first protocol
        run.update(success_in_file=float(stored.mean()), agreement=float(np.mean(stored == success)))
    print(f"{len(qpos)} grasps ({args.setting}) on {len(objs)} objects, {workers} workers: load {run['load_s']:.1f} s, "
          f"scenes {run['scenes_s']:.1f} s, pool start {run['pool_start_s']:.1f} s, tests {run['run_s']:.2f} s "
          f"({run['grasp_tests_per_s']:.1f} tests/s); success {run['success']:.4f}"
          + (f", file {run['success_in_file']:.4f}, agreement {run['agreement']:.4f}" if "agreement" in run else ""))
    results.append_runs(args.out, [run])
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
