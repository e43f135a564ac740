"""C MuJoCo grasp tests with the object wrench in Python floats (``ObjectWrench``) against numpy ``object_xfrc``.

The C backend sets the object's damping + load wrench before every substep (5,000 per ``scenediffuser`` test).
Until 2026-12-24 it called ``object_xfrc`` with numpy there, about 100 us of array overhead a call against about
50 us for the ``mj_step`` it feeds. This script times ``run_one`` both ways in one process on the same grasps (no
early exit, so every test runs all 500 frames) and checks that the verdicts agree: the two differ by float rounding
only, which a chaotic rollout can amplify into another verdict for a marginal grasp.

Grasp sets: ``bench`` (the perturbed closed grasps of ``evals/bench_grasp_eval.py``) and ``dataset`` (the first
``--per-object`` validated and failed candidates of ``--objects`` in the shipped ``assets/grasps_multidex_like``).
Writes ``--out`` (default docs/results/bench_mujoco_wrench.json): {runs: [{set, grasps, s_per_test_scalar,
s_per_test_numpy, speedup, same_verdicts, max_position_diff_m, machine, command, date}]}.

  python evals/bench_mujoco_wrench.py --bench 8 --objects ycb+hammer ycb+gelatin_box --per-object 4
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


class _NumpyWrench:
    """The array form (``object_xfrc`` with numpy), as the C backend called it before ``ObjectWrench``."""

    def __init__(self, scene):
        self.scene = scene

    def __call__(self, q, v, phase):
        from sdjax.sim._common import object_xfrc

        sc = self.scene
        return object_xfrc(np, sc.protocol, np.asarray(q), np.asarray(v), phase, sc.obj_mass, sc.obj_com,
                           sc.obj_inertia, sc.obj_volume)


def _passes(r: dict, pr) -> bool:
    """The protocol's verdict of one ``run_one`` result (``sdjax.sim``'s shared pass rule)."""
    from sdjax.sim import verdicts_from_trajectories
    from sdjax.sim._mujoco_backend import stack_results

    return bool(verdicts_from_trajectories(*stack_results([r], pr.num_frames), pr, "mujoco").success[0])


def time_set(name: str, scene_grasps: list, log) -> dict:
    """``scene_grasps``: [(scene, q30 (B, 30))]; both wrenches on every grasp, alternating."""
    from sdjax.sim._mujoco_backend import run_one

    t_new = t_old = 0.0
    same, n, dmax = 0, 0, 0.0
    for sc, q30 in scene_grasps:
        for q in q30:
            t = time.perf_counter()
            a = run_one(sc, q)
            t_new += time.perf_counter() - t
            t = time.perf_counter()
            b = run_one(sc, q, wrench=_NumpyWrench(sc))
            t_old += time.perf_counter() - t
            same += _passes(a, sc.protocol) == _passes(b, sc.protocol)
            n += 1
            if a["finite"] and b["finite"]:
                dmax = max(dmax, float(np.max(np.abs(a["frame_pos"] - b["frame_pos"]))))
    run = dict(set=name, grasps=n, s_per_test_scalar=t_new / n, s_per_test_numpy=t_old / n, speedup=t_old / t_new,
               same_verdicts=same / n, max_position_diff_m=dmax)
    log(f"{name}: {n} grasps, {run['s_per_test_scalar']:.3f} s/test scalar vs {run['s_per_test_numpy']:.3f} numpy "
        f"({run['speedup']:.2f}x), same verdicts {same}/{n}, max |d pos| {dmax:.1e} m")
    return run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--bench", type=int, default=8, help="grasps of the bench_grasp_eval.py set (0: skip)")
    p.add_argument("--objects", nargs="*", default=["ycb+hammer", "ycb+gelatin_box", "contactdb+torus_medium"],
                   help="shipped-dataset objects (none: skip the dataset set)")
    p.add_argument("--per-object", type=int, default=4, help="dataset grasps per object (half validated, half failed)")
    p.add_argument("--out", default=str(ROOT / "docs/results/bench_mujoco_wrench.json"))
    args = p.parse_args(argv)

    from bench_grasp_eval import grasp_set, make_object

    from sdjax import results
    from sdjax.data.objects import get_object
    from sdjax.robots import load_hand
    from sdjax.sim import build_grasp_scene
    from sdjax.sim._common import qpos33_to_sim

    log = lambda m: print(m, flush=True)  # noqa: E731
    hand = load_hand("shadowhand")
    runs = []
    if args.bench:
        obj, half_width = make_object("cylinder_large", 0.625)
        g, _ = grasp_set(hand, obj, half_width, args.bench, 0)
        sc = build_grasp_scene(hand, obj, "scenediffuser")
        runs.append(time_set("bench", [(sc, sc.to_sim(qpos33_to_sim(g)))], log))
    if args.objects:
        ds = np.load(ROOT / "assets/grasps_multidex_like/grasps.npz", allow_pickle=False)
        sets = []
        for o in args.objects:
            rows = np.where(ds["object_name"] == o)[0]
            if not len(rows):
                raise SystemExit(f"{o!r} has no grasps in assets/grasps_multidex_like")
            ok = ds["success_scenediffuser"][rows]
            half = max(1, args.per_object // 2)
            pick = np.r_[rows[ok][:half], rows[~ok][:args.per_object - half]]
            sc = build_grasp_scene(hand, get_object(o), "scenediffuser")
            sets.append((sc, sc.to_sim(qpos33_to_sim(ds["qpos"][pick]))))
        runs.append(dict(time_set("dataset", sets, log), objects=list(args.objects)))
    runs = [results.stamp(r) for r in runs]
    results.append_runs(args.out, runs, key=("set", "machine"))
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
