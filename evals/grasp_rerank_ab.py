"""Compare grasp scorers as rerankers on the same candidates (a paired test).

``sdjax-eval --rerank-scorer S --rerank-k K`` draws K grasps per kept one, refines them and keeps each object's best
by S. Two such evaluations with different scorers draw the same candidates only up to GPU run-to-run noise, and each
tests its own selection, so their difference mixes selection with noise. This script draws and refines the
candidates once, selects each object's best ``--per-object`` by every scorer, and physics-tests the union of the
selections once (a grasp chosen by several scorers is tested once), so the scorers differ only in what they choose.

Reports, per scorer: success (all); per pair of scorers: the grasps both chose, and the grasps only one chose with
how many of those passed. Both keep ``--per-object`` grasps of every object, so each swaps in as many grasps as the
other swaps out, and the success difference is (passes only the second chose - passes only the first chose) / kept.
An exact two-sided sign test on those passes (equally likely from either side if the scorers choose equally well)
gives its p-value.

    python evals/grasp_rerank_ab.py --ckpt runs/grasp_h100 --scorers assets/grasp_scorer.npz \\
        assets/grasp_scorer_squeeze.npz --per-object 32 --rerank-k 4 --workers 2
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sign_test_p(b: int, c: int) -> float:
    """Exact two-sided sign test of b against c successes (a binomial test of b out of n = b + c at 1/2)."""
    from scipy.stats import binomtest

    n = b + c
    return 1.0 if n == 0 else float(binomtest(b, n, 0.5).pvalue)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ckpt", required=True, help="a grasp_multidex training directory (sdjax-train output)")
    p.add_argument("--scorers", nargs="+", required=True,
                   help="scorer files (evals/grasp_scorer.py --save-scorer); PATH@D ranks the candidates deeper "
                        "than D mm after the rest (sdjax-eval --rerank-max-depth-mm D), so one scorer can be "
                        "compared with and without a depth cap")
    p.add_argument("--objects", nargs="*", default=None, help="object names, or seen / unseen (default: unseen)")
    p.add_argument("--per-object", type=int, default=32, help="grasps kept per object by each scorer")
    p.add_argument("--rerank-k", type=int, default=4, help="candidates drawn per kept grasp")
    p.add_argument("--guidance-scale", type=float, default=0.0, help="lambda of the penetration guidance (0 = off)")
    p.add_argument("--refine-steps", type=int, default=60, help="refinement steps of every candidate (0 = off)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--out", default=str(ROOT / "docs/results/grasp_rerank_ab.json"), help="results JSON")
    args = p.parse_args(argv)
    if len(args.scorers) < 2:
        p.error("--scorers: give at least two scorer files to compare")
    specs = {}
    for s in args.scorers:
        path, _, cap = s.partition("@")
        if not Path(path).is_file():
            p.error(f"--scorers: no such file {path}")
        try:
            specs[s] = (path, float(cap) if cap else None)
        except ValueError:
            p.error(f"--scorers: {s}: expected PATH or PATH@D with D a depth in mm")
    if args.per_object < 1 or args.rerank_k < 2:
        p.error("--per-object >= 1 and --rerank-k >= 2 expected (with K = 1 every scorer keeps every candidate)")

    from experiments import grasp_multidex as gm
    from sdjax import train
    from sdjax.results import command_line, machine_name, today, write_json
    from sdjax.robots import build_kinematics, load_hand
    from sdjax.sim import get_protocol
    from sdjax.synth import RefineConfig, load_scorer

    loaded = train.load_checkpoint(args.ckpt)
    cfg = loaded.cfg
    names = gm.eval_objects(cfg, args.objects)
    t0 = time.perf_counter()
    g = gm.sample_grasps(cfg, loaded, names, args.per_object * args.rerank_k, guidance_scale=args.guidance_scale,
                         seed=args.seed)
    if args.refine_steps > 0:
        g = gm.refine_sampled(cfg, g, names, RefineConfig(steps=args.refine_steps))
    print(f"drew and refined {len(g['qpos'])} candidates in {time.perf_counter() - t0:.1f} s")
    # each scorer's selection, as candidate row indices (rerank_sampled keeps rows in drawn order)
    g["row"] = np.arange(len(g["qpos"]))
    chosen = {}
    for s, (path, cap) in specs.items():
        kept = gm.rerank_sampled(cfg, g, names, load_scorer(path), args.per_object, max_depth_mm=cap)
        chosen[s] = np.sort(kept["row"])
    union = np.unique(np.concatenate(list(chosen.values())))
    print(f"physics test of {len(union)} distinct grasps (the union of {len(args.scorers)} selections of "
          f"{len(next(iter(chosen.values())))}) ...")
    ok, sim_s = gm.physics_test(load_hand(cfg.data.hand), names, g["qpos"][union], g["object_name"][union],
                                get_protocol("scenediffuser"), "mujoco", args.workers, early_exit=True)
    passed = dict(zip(union.tolist(), np.asarray(ok, bool).tolist()))
    # the results file's penetration (nearest-point rule): mean max depth over the passing grasps, mm
    pen = dict(zip(union.tolist(), (1000.0 * gm.grasp_penetration(build_kinematics(load_hand(cfg.data.hand)),
                                                                  g["qpos"][union], g["object_name"][union],
                                                                  names)).tolist()))
    rows = []
    for s, idx in chosen.items():
        succ = np.array([passed[i] for i in idx])
        depth = np.array([pen[i] for i in idx])
        pen_ok = float(np.maximum(depth[succ], 0.0).mean()) if succ.any() else float("nan")
        rows.append({"scorer": s, "max_depth_mm": specs[s][1], "grasps": int(len(idx)),
                     "success_all": float(succ.mean()), "penetration_mm": pen_ok,
                     "mean_depth_all_mm": float(depth.mean())})
        print(f"{s}: {100 * succ.mean():.2f} % of {len(idx)}, penetration {pen_ok:.2f} mm")
    pairs = []
    for a, b in itertools.combinations(args.scorers, 2):
        sa, sb = set(chosen[a].tolist()), set(chosen[b].tolist())
        only_a, only_b = sorted(sa - sb), sorted(sb - sa)
        pa, pb = sum(passed[i] for i in only_a), sum(passed[i] for i in only_b)
        pairs.append({"a": a, "b": b, "both": len(sa & sb), "only_a": len(only_a), "only_a_passed": int(pa),
                      "only_b": len(only_b), "only_b_passed": int(pb),
                      "success_diff": float((pb - pa) / max(len(sa), 1)),
                      "sign_test_p": sign_test_p(int(pa), int(pb))})
        print(f"{a} vs {b}: {len(sa & sb)} chosen by both; {len(only_a)} only by the first ({pa} passed), "
              f"{len(only_b)} only by the second ({pb} passed); sign test p = {pairs[-1]['sign_test_p']:.3f}")
    rec = {"machine": machine_name(), "date": today(), "command": command_line(), "checkpoint": args.ckpt,
           "step": loaded.step, "weights": loaded.weights, "objects": names, "per_object": args.per_object,
           "rerank_k": args.rerank_k, "guidance_scale": args.guidance_scale, "refine_steps": args.refine_steps,
           "seed": args.seed, "protocol": "scenediffuser", "backend": "mujoco", "tested": int(len(union)),
           "simulate_s": sim_s, "scorers": rows, "pairs": pairs}
    write_json(Path(args.out), rec)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
