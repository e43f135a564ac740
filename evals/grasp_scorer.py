"""Can geometry predict the physics verdict? Train and cross-validate a grasp scorer (``sdjax.synth.GraspScorer``).

Labelled grasps come from the synthesizer's candidate shards (``--parts``: every candidate with its
``success_scenediffuser`` verdict, passing or not) and from model samples evaluated with
``sdjax-eval --exp grasp_multidex --save-grasps F.npz`` (``--evaluated``). Every grasp gets the features of
``sdjax.synth.grasp_features``; folds are by object, so each AUC is measured on objects the scorer never saw.

Reported:
  * per source, the ROC AUC of each single feature (oriented so that 0.5 is chance and 1 is perfect);
  * the by-object cross-validated ROC AUC of the scorer on the training data;
  * with ``--test`` (samples of other objects): the AUC of scorers of several sizes fitted on all training data, and
    best-of-K selection: per object, the pass rate of the top 1/K of its grasps by score against the base rate,
    the gain that drawing K candidates per grasp and keeping the best (``sdjax-eval --rerank-scorer``) would bring.

    python evals/grasp_scorer.py --evaluated seen.npz --test unseen.npz --save-scorer assets/grasp_scorer.npz

Writes docs/results/grasp_scorer.json (``--out``) and prints tables.
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import numpy as np

from sdjax.results import RESULTS_DIR, stamp, write_json


def load_parts(folder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos (N, 33), object_name (N,), success (N,)) of every candidate in the synthesis shards of ``folder`` on
    the seen (training) objects: the shipped shards also hold the unseen objects' grasps (the dataset wants all 58
    objects, as MultiDex has them), which must not train a scorer that ranks grasps on those objects."""
    from sdjax.data.objects import list_objects

    seen = set(list_objects("seen"))
    q, n, s = [], [], []
    for f in sorted(glob.glob(str(Path(folder) / "*.npz"))):
        z = np.load(f, allow_pickle=True)
        if str(z["name"]) not in seen:
            continue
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


def features(qpos, names, squeeze: bool = False) -> tuple[np.ndarray, tuple[str, ...]]:
    """(N, F) ``grasp_features`` of every row (the hand and stacked objects ``sdjax-eval --rerank-scorer`` uses);
    ``squeeze``: with the squeeze-target features."""
    from experiments import grasp_multidex as gm
    from sdjax.synth import batch_features, feature_names

    sh = gm._synth_hand("shadowhand")
    uniq = tuple(sorted(set(names.tolist())))
    objs = gm._synth_objects(uniq)
    idx = gm.object_index(uniq, names)
    out = [np.asarray(batch_features(sh, objs, idx[i:i + 2048], qpos[i:i + 2048], squeeze))
           for i in range(0, len(qpos), 2048)]
    return np.concatenate(out), feature_names(sh, squeeze)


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


SIZES = ((0, 0), (32, 1), (64, 2), (128, 2))  # (hidden, layers) compared on the test set; (0, 0): logistic


def labelled(label: str, qpos, names, success, squeeze: bool = False) -> dict:
    """A labelled source: its grasps' features and verdicts."""
    x, fnames = features(qpos, names, squeeze)
    return {"label": label, "x": x, "y": np.asarray(success, bool), "names": np.asarray(names), "fnames": fnames}


def single_feature_auc(src: dict) -> dict:
    from sdjax.synth import roc_auc

    out = {}
    for j, f in enumerate(src["fnames"]):
        a = roc_auc(src["x"][:, j], src["y"])
        out[f] = {"auc": float(max(a, 1 - a)), "higher_passes": bool(a >= 0.5)}
    return out


def object_mean_pass_rate(y, names) -> float:
    return float(np.mean([y[names == n].mean() for n in sorted(set(names.tolist()))]))


def selection_row(logit, src: dict, ks) -> dict:
    from sdjax.synth import roc_auc

    return {"auc": roc_auc(logit, src["y"]),
            "best_of_k": {str(k): top_fraction_pass_rate(logit, src["y"], src["names"], k) for k in ks}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default="assets/grasps_multidex_like/parts",
                   help="training: folder of synthesis shards (every candidate with its verdict); '' = none")
    p.add_argument("--evaluated", nargs="*", default=[],
                   help="training: sdjax-eval --save-grasps files (model samples with verdicts)")
    p.add_argument("--test", nargs="*", default=[],
                   help="held out: sdjax-eval --save-grasps files of other objects than the training ones; the "
                        "scorer fitted on the training sources is scored on them")
    p.add_argument("--folds", type=int, default=5, help="cross-validation folds (by object) within the training data")
    p.add_argument("--steps", type=int, default=2000, help="scorer training steps per fit")
    p.add_argument("--ks", default="2,4,8", help="best-of-K selections to report")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--squeeze-features", action="store_true",
                   help="add the squeeze-target features (where the test's squeeze drives the fingers, how deep they "
                        "press there and whether those pushes cancel; sdjax.synth.grasp_features(squeeze=True))")
    p.add_argument("--save-scorer", default=None, metavar="NPZ",
                   help="write the scorer fitted on every training source here (sdjax-eval --rerank-scorer)")
    p.add_argument("--out", default=str(RESULTS_DIR / "grasp_scorer.json"))
    args = p.parse_args(argv)
    from sdjax.synth import train_scorer

    ks = tuple(int(k) for k in args.ks.split(","))
    train = []
    if args.parts:
        train.append(labelled("synthesis candidates", *load_parts(args.parts), squeeze=args.squeeze_features))
    if args.evaluated:
        train.append(labelled("model samples", *load_evaluated(args.evaluated), squeeze=args.squeeze_features))
    if not train:
        raise SystemExit("grasp_scorer: give --parts and/or --evaluated")
    test = (labelled("held-out model samples", *load_evaluated(args.test), squeeze=args.squeeze_features)
            if args.test else None)
    overlap = set() if test is None else set(test["names"].tolist()) & set(
        np.concatenate([s["names"] for s in train]).tolist())
    if overlap:
        raise SystemExit(f"grasp_scorer: --test shares objects with the training data: {sorted(overlap)[:5]}")
    fnames = train[0]["fnames"]
    X = np.concatenate([s["x"] for s in train])
    Y = np.concatenate([s["y"] for s in train])
    N = np.concatenate([s["names"] for s in train])
    rows = []
    for s in train + ([test] if test else []):
        rows.append({"source": s["label"], "grasps": int(len(s["y"])), "objects": len(set(s["names"].tolist())),
                     "pass_rate": float(s["y"].mean()), "pass_rate_object_mean": object_mean_pass_rate(s["y"], s["names"]),
                     "single_feature_auc": single_feature_auc(s)})
    held = np.zeros(len(Y))
    for m in folds_by_object(N, args.folds, args.seed):
        held[m] = np.asarray(train_scorer(X[~m], Y[~m], steps=args.steps, seed=args.seed).logit(X[m]))
    cv = {"folds": args.folds, **selection_row(held, {"y": Y, "names": N}, ks),
          "pass_rate_object_mean": object_mean_pass_rate(Y, N)}
    print(f"training data: {len(Y)} grasps on {len(set(N.tolist()))} objects; {args.folds}-fold by-object AUC "
          f"{cv['auc']:.3f}")
    rec = {"command": "python evals/grasp_scorer.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "sources": rows, "cross_validation": cv, "features": list(fnames)}
    for r in rows:
        top = sorted(r["single_feature_auc"].items(), key=lambda kv: -kv[1]["auc"])[:5]
        print(f"  {r['source']}: {r['grasps']} grasps, pass rate {r['pass_rate']:.3f}; best single features: "
              + ", ".join(f"{k} {v['auc']:.3f}" for k, v in top))
    if test is not None:
        base = object_mean_pass_rate(test["y"], test["names"])
        rec["test"] = {"grasps": int(len(test["y"])), "objects": sorted(set(test["names"].tolist())),
                       "pass_rate_object_mean": base, "sizes": []}
        print(f"held out: {len(test['y'])} grasps on {len(rec['test']['objects'])} objects, base pass rate {base:.3f}")
        for hidden, layers in SIZES:
            for seed in (args.seed, args.seed + 1):
                sc = train_scorer(X, Y, steps=args.steps, seed=seed, hidden=max(hidden, 1), layers=layers)
                r = {"hidden": hidden, "layers": layers, "seed": seed,
                     **selection_row(np.asarray(sc.logit(test["x"])), test, ks)}
                rec["test"]["sizes"].append(r)
                print(f"  hidden {hidden:3d} x {layers}, seed {seed}: AUC {r['auc']:.3f}; top 1/K pass rate "
                      + ", ".join(f"K={k} {v:.3f}" for k, v in r["best_of_k"].items()))
    if args.save_scorer:
        sc = train_scorer(X, Y, steps=args.steps, seed=args.seed, feature_names=fnames)
        rec["scorer"] = {"path": str(sc.save(args.save_scorer)), "hidden": int(sc.weights[0].shape[1]),
                         "layers": len(sc.weights) - 1, "steps": args.steps,
                         "trained_on": [r["source"] for r in rows[:len(train)]], "grasps": int(len(Y))}
        if test is not None:
            rec["scorer"]["test"] = selection_row(np.asarray(sc.logit(test["x"])), test, ks)
        print(f"wrote {args.save_scorer}")
    write_json(Path(args.out), stamp(rec))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
