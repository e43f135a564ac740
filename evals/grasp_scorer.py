"""Can geometry predict the physics verdict? Train and cross-validate a grasp scorer (``sdjax.synth.GraspScorer``).

Labelled grasps come from the synthesizer's candidate shards (``--parts``: every candidate with its
``success_scenediffuser`` verdict, passing or not) and from model samples evaluated with
``sdjax-eval --exp grasp_multidex --save-grasps F.npz`` (``--evaluated``). Every grasp gets the features of
``sdjax.synth.grasp_features``; folds are by object, so each AUC is measured on objects the scorer never saw.

Reported per source (``--parts`` candidates, ``--evaluated`` samples):
  * the ROC AUC of each single feature (oriented so that 0.5 is chance and 1 is perfect);
  * the held-out ROC AUC of the MLP scorer;
  * best-of-K selection: per object, the pass rate of the top 1/K of grasps by held-out score against the base
    rate, the gain reranking K candidates per grasp would bring.

    python evals/grasp_scorer.py --evaluated runs/eval_samples.npz --save-scorer runs/grasp_scorer.npz

Writes docs/results/grasp_scorer.json (``--out``) and prints tables.
"""

from __future__ import annotations

import argparse
import glob
import time
from pathlib import Path

import numpy as np

from sdjax.results import RESULTS_DIR, stamp, write_json


def load_parts(folder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos (N, 33), object_name (N,), success (N,)) of every candidate in the synthesis shards of ``folder``."""
    q, n, s = [], [], []
    for f in sorted(glob.glob(str(Path(folder) / "*.npz"))):
        z = np.load(f, allow_pickle=True)
        q.append(z["qpos"])
        n.append(np.full(len(z["qpos"]), str(z["name"])))
        s.append(np.asarray(z["success_scenediffuser"], bool))
    if not q:
        raise SystemExit(f"grasp_scorer: no synthesis shards (*.npz) in {folder}")
    return np.concatenate(q), np.concatenate(n), np.concatenate(s)


def load_evaluated(paths) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows of ``sdjax-eval --save-grasps`` files."""
    q, n, s = [], [], []
    for p in paths:
        z = np.load(p)
        if str(z["kind"]) != "evaluated_grasps":
            raise SystemExit(f"grasp_scorer: {p} is not a --save-grasps file")
        q.append(z["qpos"]), n.append(z["object_name"]), s.append(z["success"])
    return np.concatenate(q), np.concatenate(n), np.concatenate(s).astype(bool)


def features(qpos, names) -> tuple[np.ndarray, tuple[str, ...]]:
    """(N, F) ``grasp_features`` of every row, objects stacked once."""
    from sdjax.data import objects
    from sdjax.robots import load_hand
    from sdjax.synth import batch_features, build_synth_hand, feature_names, stack_objects, synth_object

    sh = build_synth_hand(load_hand("shadowhand"))
    uniq = sorted(set(names.tolist()))
    objs = stack_objects([synth_object(o) for o in objects.get_objects(uniq)])
    idx = np.searchsorted(np.asarray(uniq), names)
    out = [np.asarray(batch_features(sh, objs, idx[i:i + 2048], qpos[i:i + 2048])) for i in range(0, len(qpos), 2048)]
    return np.concatenate(out), feature_names(sh)


def folds_by_object(names: np.ndarray, k: int, seed: int) -> list[np.ndarray]:
    """``k`` boolean test masks, each holding out a disjoint set of objects."""
    uniq = np.array(sorted(set(names.tolist())))
    perm = np.random.default_rng(seed).permutation(len(uniq))
    groups = np.array_split(uniq[perm], min(k, len(uniq)))
    return [np.isin(names, g) for g in groups]


def top_fraction_pass_rate(score, success, names, k: int) -> float:
    """Mean over objects of the pass rate of each object's top ceil(n / k) grasps by ``score``."""
    rates = []
    for n in sorted(set(names.tolist())):
        m = np.flatnonzero(names == n)
        top = m[np.argsort(-score[m], kind="mergesort")[: int(np.ceil(len(m) / k))]]
        rates.append(success[top].mean())
    return float(np.mean(rates))


def analyse(src: str, qpos, names, success, folds: int, seed: int, steps: int, ks=(2, 4, 8)) -> dict:
    from sdjax.synth import roc_auc, train_scorer

    t0 = time.perf_counter()
    x, fnames = features(qpos, names)
    feat_s = time.perf_counter() - t0
    single = {}
    for j, f in enumerate(fnames):
        a = roc_auc(x[:, j], success)
        single[f] = {"auc": float(max(a, 1 - a)), "higher_passes": bool(a >= 0.5)}
    held = np.zeros(len(success))
    for test in folds_by_object(names, folds, seed):
        sc = train_scorer(x[~test], success[~test], steps=steps, seed=seed, feature_names=fnames)
        held[test] = np.asarray(sc.logit(x[test]))
    base = float(np.mean([success[names == n].mean() for n in sorted(set(names.tolist()))]))
    return {"source": src, "grasps": int(len(success)), "objects": len(set(names.tolist())),
            "pass_rate": float(success.mean()), "pass_rate_object_mean": base, "feature_s": feat_s,
            "scorer_auc_heldout": roc_auc(held, success), "folds": folds,
            "best_of_k_heldout": {str(k): top_fraction_pass_rate(held, success, names, k) for k in ks},
            "single_feature_auc": single}, x, fnames


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default="assets/grasps_multidex_like/parts",
                   help="folder of synthesis shards (every candidate with its verdict); '' = none")
    p.add_argument("--evaluated", nargs="*", default=[], help="sdjax-eval --save-grasps files")
    p.add_argument("--folds", type=int, default=5, help="cross-validation folds (by object)")
    p.add_argument("--steps", type=int, default=3000, help="scorer training steps per fit")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-scorer", default=None, metavar="NPZ",
                   help="also fit a scorer on every labelled grasp given and write it here (sdjax-eval --rerank-scorer)")
    p.add_argument("--out", default=str(RESULTS_DIR / "grasp_scorer.json"))
    args = p.parse_args(argv)
    from sdjax.synth import train_scorer

    sources = []
    if args.parts:
        sources.append(("synthesis candidates", *load_parts(args.parts)))
    if args.evaluated:
        sources.append(("model samples", *load_evaluated(args.evaluated)))
    if not sources:
        raise SystemExit("grasp_scorer: give --parts and/or --evaluated")
    rows, xs, ys = [], [], []
    for src, q, n, s in sources:
        r, x, fnames = analyse(src, q, n, s, args.folds, args.seed, args.steps)
        rows.append(r), xs.append(x), ys.append(s)
        top = sorted(r["single_feature_auc"].items(), key=lambda kv: -kv[1]["auc"])[:6]
        print(f"{src}: {r['grasps']} grasps on {r['objects']} objects, pass rate {r['pass_rate']:.3f}; "
              f"held-out scorer AUC {r['scorer_auc_heldout']:.3f}")
        print("  best single features: " + ", ".join(f"{k} {v['auc']:.3f}" for k, v in top))
        print("  pass rate of the top 1/K per object (held out): base {:.3f}; ".format(r["pass_rate_object_mean"])
              + ", ".join(f"K={k}: {v:.3f}" for k, v in r["best_of_k_heldout"].items()))
    rec = {"command": "python evals/grasp_scorer.py " + " ".join(argv or __import__("sys").argv[1:]),
           "sources": rows}
    if args.save_scorer:
        sc = train_scorer(np.concatenate(xs), np.concatenate(ys), steps=args.steps, seed=args.seed,
                          feature_names=fnames)
        rec["scorer"] = str(sc.save(args.save_scorer))
        print(f"wrote {rec['scorer']}")
    write_json(Path(args.out), stamp(rec))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
