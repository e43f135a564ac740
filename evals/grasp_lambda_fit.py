"""Trainable guidance scale for grasp_multidex (appendix F): freeze a trained checkpoint, fit the GuidanceScaleMLP
(timestep embedding -> lambda(t)) against penetration + success surrogates (``sdjax.tasks.grasp_lambda``), write
the learned lambda(t) to JSON, plot it against the denoising step, and evaluate guided sampling with the learned
schedule against fixed lambdas with the ``sdjax-eval --exp grasp_multidex`` protocol (unseen objects, physics test).

The fit uses the checkpoint's training (seen) objects; the evaluation uses the unseen ones.

    python evals/grasp_lambda_fit.py --quick                       # CPU, a few minutes, runs/grasp_demo
    python evals/grasp_lambda_fit.py --ckpt runs/grasp_h100 --sim mjx --per-object 64

Writes ``--out`` (docs/results/grasp_lambda_fit.json: lambda_table, fit history and objective before / after,
evaluation rows, machine / command / date), ``--plot`` (docs/img/grasp_learned_lambda.png) and re-renders
docs/results_grasp.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

QUICK = {"iters": 40, "batch": 16, "eval_batch": 16, "per_object": 4, "n_objects": 10, "first_order": True}


def plot_lambda(table: np.ndarray, history: list[dict], path: Path, *, init_scale: float, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = len(table)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6), gridspec_kw={"width_ratios": [1.6, 1]})
    steps = np.arange(T, 0, -1)  # denoising step T .. 1 (t = step - 1)
    a.plot(steps, np.asarray(table)[steps - 1], lw=2, label="learned lambda(t)")
    a.axhline(init_scale, color="gray", ls="--", lw=1, label=f"initial constant {init_scale:g}")
    a.set_xlim(T, 1)
    a.set_xlabel("denoising step (T ... 1, sampling runs left to right)")
    a.set_ylabel("guidance scale lambda")
    a.set_title("learned guidance scale" + (f" ({title})" if title else ""))
    a.legend(loc="best", fontsize=8)
    a.grid(alpha=0.3)
    if history:
        it = [h["iter"] for h in history]
        loss = np.array([h["loss"] for h in history])
        b.plot(it, loss, color="C1", alpha=0.4, lw=1)
        k = max(1, len(loss) // 10)
        if len(loss) >= k:
            sm = np.convolve(loss, np.ones(k) / k, mode="valid")
            b.plot(it[k - 1:], sm, color="C1", lw=2, label=f"moving mean ({k})")
        b.set_xlabel("fit step")
        b.set_ylabel("objective (training batch)")
        b.set_title("fit objective")
        b.grid(alpha=0.3)
        b.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def make_parser() -> argparse.ArgumentParser:
    from sdjax.tasks.grasp_lambda import LambdaFitConfig

    d = LambdaFitConfig()
    p = argparse.ArgumentParser(prog="python evals/grasp_lambda_fit.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ckpt", default=str(ROOT / "runs" / "grasp_demo"), help="trained grasp_multidex checkpoint "
                   "(frozen)")
    p.add_argument("--iters", type=int, default=d.iters, help="Adam steps on the MLP")
    p.add_argument("--batch", type=int, default=d.batch, help="(seen object, random rotation) pairs per step")
    p.add_argument("--eval-batch", type=int, default=d.eval_batch, help="fixed batch the objective is reported on")
    p.add_argument("--lr", type=float, default=d.lr, help="Adam learning rate")
    p.add_argument("--init-scale", type=float, default=d.init_scale, help="the MLP's initial constant lambda")
    p.add_argument("--w-pen", type=float, default=d.w_pen, help="weight of the penetration sum (m)")
    p.add_argument("--w-contact", type=float, default=d.w_contact, help="weight of the contact distance (mm)")
    p.add_argument("--w-prox", type=float, default=d.w_prox, help="weight of the squared distance to the unguided "
                   "sample (normalised units)")
    p.add_argument("--contact-k", type=int, default=d.contact_k, help="hand points in the contact distance")
    p.add_argument("--first-order", action="store_true",
                   help="hold the guidance gradient constant in the backward pass (no Hessian-vector product; faster)")
    p.add_argument("--fit-objects", nargs="*", default=None,
                   help="objects to fit on (default: the checkpoint's training objects)")
    p.add_argument("--compare", default="0.1,0.5,1.0", help="fixed lambdas to evaluate beside the learned schedule")
    p.add_argument("--no-eval", action="store_true", help="fit and plot only (no physics evaluation)")
    p.add_argument("--sim", choices=("mujoco", "mjx"), default="mujoco", help="physics backend of the evaluation")
    p.add_argument("--protocol", default="scenediffuser", choices=("scenediffuser", "strict"), help="grasp test")
    p.add_argument("--per-object", type=int, default=64, help="grasps per unseen test object in the evaluation")
    p.add_argument("--objects", nargs="*", default=None, help="evaluation objects (default: the unseen split)")
    p.add_argument("--n-objects", type=int, default=None, help="evaluate on the first N objects only")
    p.add_argument("--workers", type=int, default=None, help="processes for --sim mujoco")
    p.add_argument("--seed", type=int, default=0, help="fit seed and evaluation sampling seed")
    p.add_argument("--out", default=str(ROOT / "docs" / "results" / "grasp_lambda_fit.json"), help="results JSON")
    p.add_argument("--plot", default=str(ROOT / "docs" / "img" / "grasp_learned_lambda.png"), help="figure path")
    p.add_argument("--no-render", action="store_true", help="do not re-render docs/results_grasp.md")
    p.add_argument("--quick", action="store_true",
                   help=f"CPU-sized: {QUICK['iters']} first-order fit steps of {QUICK['batch']}, evaluation on "
                        f"{QUICK['n_objects']} objects x {QUICK['per_object']} (explicit options still win)")
    return p


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    args = make_parser().parse_args(argv)
    given = {a.split("=")[0] for a in argv if a.startswith("--")}
    if args.quick:
        for k, v in QUICK.items():
            if f"--{k.replace('_', '-')}" not in given and not (k == "n_objects" and "--objects" in given):
                setattr(args, k, v)
    from sdjax import results, train
    from sdjax.robots import build_kinematics, load_hand
    from sdjax.tasks import grasp as task
    from sdjax.tasks import grasp_lambda as gl

    import grasp_ablation as ga

    loaded = train.load_checkpoint(args.ckpt)
    cfg = loaded.cfg
    fit_names = args.fit_objects or list(loaded.meta.get("train_objects", []))
    if not fit_names:
        sys.exit("grasp_lambda_fit: the checkpoint has no train_objects; pass --fit-objects")
    fcfg = gl.LambdaFitConfig(iters=args.iters, batch=args.batch, lr=args.lr, init_scale=args.init_scale,
                              w_pen=args.w_pen, w_contact=args.w_contact, w_prox=args.w_prox,
                              contact_k=args.contact_k, eval_batch=args.eval_batch, first_order=args.first_order,
                              seed=args.seed)
    compare = tuple(float(c) for c in args.compare.split(",") if c)
    make_batch, sdf = gl.grasp_batch_maker(fit_names, cfg.data.num_points)
    norm = task.GraspNormalizer.from_dict(loaded.meta["normalizer"]) if loaded.meta.get("normalizer") else (
        task.multidex_normalizer())
    objective = task.PenetrationObjective(build_kinematics(load_hand(cfg.data.hand)), sdf, norm)
    print(f"fitting lambda(t) on {len(fit_names)} objects with {args.ckpt} (T = {cfg.diffusion.steps}) frozen")
    res = gl.fit_guidance_scale(loaded.module(), loaded.schedule, objective, make_batch, fcfg, compare=compare)
    table = res.table
    rec = {"experiment": "grasp_lambda_fit", "checkpoint": str(Path(args.ckpt).resolve().relative_to(ROOT))
           if Path(args.ckpt).resolve().is_relative_to(ROOT) else str(args.ckpt), "step": loaded.step,
           "fit_objects": fit_names, "lambda_table": table.tolist(),
           "lambda_table_note": "lambda_table[t] for t = 0 .. T-1; sampling runs t = T-1 (first step) down to 0",
           "fit": {"config": dataclasses.asdict(fcfg), "history": res.history, "before": res.before,
                   "after": res.after, "unguided": res.unguided,
                   "constants": {f"{k:g}": v for k, v in res.constants.items()}, "seconds": res.seconds}}
    plot_lambda(table, res.history, Path(args.plot), init_scale=fcfg.init_scale,
                title=f"{Path(args.ckpt).name}, T = {len(table)}")
    print(f"wrote {args.plot}")
    if not args.no_eval:
        names = ga.resolve_objects(cfg, args.objects, args.n_objects)
        settings = [("w/o (0)", 0.0)] + [(f"{c:g}", c) for c in compare if c > 0]
        settings += [(f"{float(table.mean()):.4f} (constant = learned mean)", float(table.mean())),
                     ("learned lambda(t)", gl.table_scale(table))]
        t0 = time.perf_counter()
        evs = ga.evaluate_many([(label, loaded, scale) for label, scale in settings], names, args.per_object,
                               sim=args.sim, protocols=(args.protocol,), seed=args.seed, workers=args.workers)
        rows = []
        for label, scale in settings:
            m = evs[label][args.protocol]
            print(f"  lambda {label}: success {100 * m['success_all']:.1f} %, div {m['diversity_rad']:.4f}, "
                  f"pen {m['penetration_mm']:.2f} mm, mean depth (all) {m['mean_penetration_all_mm']:.2f} mm")
            rows.append({"label": label, "lambda": scale if isinstance(scale, float) else "learned",
                         args.protocol: m, "timing": evs[label]["timing"]})
        rec["evaluation"] = {"objects": names, "per_object": args.per_object, "backend": args.sim,
                             "protocol": args.protocol, "seed": args.seed, "rows": rows,
                             "wall_s": time.perf_counter() - t0}
    rec = results.stamp(rec)
    results.write_json(args.out, rec)
    print(f"wrote {args.out}")
    if not args.no_render:
        import render_grasp

        render_grasp.main()
    return rec


if __name__ == "__main__":
    main()
