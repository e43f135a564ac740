"""Robustness labels for a grasp dataset: every validated grasp of the chosen objects re-tested in C MuJoCo (protocol
``scenediffuser``) after Gaussian noise on the hand's translation and finger joints, and the count of passes stored
beside the dataset, so that training can keep the grasps that still hold (``sdjax-train --exp grasp_multidex
--data.min_robustness R``).

Why: a validated grasp that fails once its fingers move by a few hundredths of a radian is one a generative model
cannot reproduce closely enough to pass (``evals/grasp_data_robustness.py``: 96 % of the validated grasps pass again
unperturbed on their own pieces, 54 % under 2 mm / 0.05 rad noise). Training on the grasps that hold under such
noise asks the model for grasps it can miss by that much.

    python evals/grasp_robustness_labels.py --dataset runs/data/multidex_like/grasps.npz --perturbations 2 --workers 16

Noise: ``--trans-mm`` (std per translation axis, mm) and ``--joint-rad`` (std per finger joint, rad; the wrist and
the hand's rotation unchanged), ``sdjax.sim._handmade.perturb_grasps`` at level 1, seeded per grasp by
``(seed, object, row)`` so that a label does not depend on which other grasps were labeled. Geometry: the
evaluation's padded scenes (default, what ``sdjax-eval`` tests the model's samples on) or the objects' own pieces
(``--unpadded``). The file (default ``robustness.npz`` beside the dataset; ``sdjax.data.grasp_dataset.
save_robustness``) is written after every chunk and a rerun with the same settings continues it. A summary goes to
``docs/results/grasp_robustness_labels.json`` (``--results``). Grasps are labeled in a seeded random order, so a
run stopped early (``--time-budget``) leaves every object with about the same share labeled.
"""

from __future__ import annotations

import argparse
import time
import zlib
from pathlib import Path

import numpy as np

from sdjax.results import RESULTS_DIR, stamp, write_json


def perturbed_copies(qpos: np.ndarray, names: np.ndarray, rows: np.ndarray, k: int, seed: int, trans_m: float,
                     joint_rad: float) -> np.ndarray:
    """(len(rows) * k, 33): ``k`` noisy copies of each grasp, grasp-major; each grasp's noise comes from its own
    generator seeded by ``(seed, crc32(object), row)``."""
    from sdjax.sim._handmade import perturb_grasps

    out = []
    for r in rows:
        s = int(np.random.SeedSequence([seed, zlib.crc32(str(names[r]).encode()), int(r)]).generate_state(1)[0])
        out.append(perturb_grasps(qpos[r:r + 1], k, s, trans_scale=trans_m, joint_scale=joint_rad, levels=(1.0,)))
    return np.concatenate(out) if out else np.zeros((0, 33))


def main(argv=None) -> int:
    import experiments
    from sdjax.data import grasp_dataset as gd
    from sdjax.robots import load_hand

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--dataset", default="runs/data/multidex_like/grasps.npz",
                   help="sdjax grasp dataset (npz); the shipped one when this path is missing")
    p.add_argument("--objects", default="seen",
                   help="split name (seen, unseen, all) or comma-separated object names whose grasps get labels")
    p.add_argument("--perturbations", type=int, default=2, help="noisy re-tests per validated grasp")
    p.add_argument("--trans-mm", type=float, default=2.0, help="translation noise std per axis, mm")
    p.add_argument("--joint-rad", type=float, default=0.05, help="finger joint noise std, rad")
    p.add_argument("--unpadded", action="store_true",
                   help="test the objects' own collision pieces instead of the evaluation's padded scenes")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--chunk", type=int, default=2000, help="grasps per physics call; the file is saved after each")
    p.add_argument("--max-grasps", type=int, default=0, help="label at most this many more grasps (0: all)")
    p.add_argument("--time-budget", type=float, default=0.0,
                   help="seconds; start no chunk after this (0: no limit); a rerun continues")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-tests", default="", metavar="NPZ",
                   help="with --perturbations 1: also write every labeled grasp's noisy copy with its verdict (the "
                        "label) as an sdjax-eval --save-grasps file, training data for evals/grasp_scorer.py "
                        "--evaluated; the copies are regenerated from the seeds, no physics is rerun")
    p.add_argument("--out", default="", help="label file (default: robustness.npz beside the dataset)")
    p.add_argument("--results", default=str(RESULTS_DIR / "grasp_robustness_labels.json"), help="summary JSON")
    a = p.parse_args(argv)
    if a.perturbations < 1 or a.chunk < 1:
        raise SystemExit("grasp_robustness_labels: --perturbations and --chunk must be >= 1")
    if a.save_tests and a.perturbations != 1:
        raise SystemExit("grasp_robustness_labels: --save-tests needs --perturbations 1 (the label is then the "
                         "verdict of the one noisy copy)")
    t_start = time.perf_counter()

    mod = experiments.get("grasp_multidex")
    cfg = experiments.load_config("grasp_multidex", None, {"data.dataset": a.dataset})
    dataset_path = Path(mod.resolve_dataset(cfg.data.dataset))
    ds = mod.load_grasps(cfg.data)
    from sdjax.cli.synth import expand_objects

    names_wanted = list(expand_objects([s.strip() for s in a.objects.split(",") if s.strip()]))
    ok = np.ones(len(ds.qpos), bool) if ds.success_scenediffuser is None else ds.success_scenediffuser.astype(bool)
    sel = np.flatnonzero(ok & np.isin(ds.object_name, names_wanted))
    if not len(sel):
        raise SystemExit(f"grasp_robustness_labels: {dataset_path} has no validated grasps of {a.objects!r}")
    settings = {"perturbations": a.perturbations, "trans_mm": a.trans_mm, "joint_rad": a.joint_rad,
                "padded": not a.unpadded, "seed": a.seed, "protocol": "scenediffuser", "backend": "mujoco"}
    out = Path(a.out) if a.out else dataset_path.with_name("robustness.npz")
    labels = gd.load_robustness(out) if out.exists() else None
    if labels is not None and labels.settings != settings:
        raise SystemExit(f"grasp_robustness_labels: {out} was made with {labels.settings}, not {settings}; "
                         "pass another --out or the same settings")
    n_pass = np.full(len(ds.qpos), -1, np.int64)
    if labels is not None:
        r = gd.match_robustness(ds, labels)
        n_pass = np.where(r >= 0, np.round(r * a.perturbations), -1).astype(np.int64)
    # in a seeded random order, so that the labels of a run stopped early cover every object alike
    todo = np.random.default_rng(a.seed).permutation(sel[n_pass[sel] < 0])
    if a.max_grasps > 0:
        todo = todo[:a.max_grasps]
    print(f"{len(sel)} validated grasps of {len(set(ds.object_name[sel].tolist()))} objects; "
          f"{len(sel) - len(sel[n_pass[sel] < 0])} labeled already, {len(todo)} to label x {a.perturbations} tests")
    hand = load_hand(cfg.data.hand)
    sim_s = 0.0
    for c0 in range(0, len(todo), a.chunk):
        if a.time_budget > 0 and time.perf_counter() - t_start > a.time_budget:
            print(f"time budget reached; {len(todo) - c0} grasps left for a rerun")
            break
        rows = todo[c0:c0 + a.chunk]
        q = perturbed_copies(ds.qpos, ds.object_name, rows, a.perturbations, a.seed, a.trans_mm / 1000.0,
                             a.joint_rad)
        names = np.repeat(ds.object_name[rows], a.perturbations)
        objs = sorted(set(names.tolist()))
        success, secs = mod.physics_test(hand, objs, q, names, "scenediffuser", "mujoco", workers=a.workers,
                                         early_exit=True, padded=not a.unpadded)
        sim_s += secs
        n_pass[rows] = np.asarray(success, bool).reshape(len(rows), a.perturbations).sum(1)
        done = np.flatnonzero(n_pass >= 0)
        gd.save_robustness(out, gd.RobustnessLabels.of(ds, done, n_pass[done] / a.perturbations, settings))
        print(f"chunk {c0 // a.chunk + 1}: {len(rows)} grasps, {len(q)} tests in {secs:.1f} s "
              f"({len(q) / max(secs, 1e-9):.1f} tests/s), perturbed pass rate {np.mean(success):.3f}; "
              f"{len(done)} labeled")

    done = sel[n_pass[sel] >= 0]
    if not len(done):
        print("no labels yet")
        return 0
    if a.save_tests:
        q = perturbed_copies(ds.qpos, ds.object_name, done, 1, a.seed, a.trans_mm / 1000.0, a.joint_rad)
        n = len(done)
        np.savez_compressed(a.save_tests, kind=np.asarray("evaluated_grasps"), protocol=np.asarray("scenediffuser"),
                            qpos=q, object_name=np.asarray(ds.object_name[done], str),
                            setting=np.full(n, "perturbed"), success=n_pass[done] >= 1,
                            qpos_sampled=ds.qpos[done], **{"lambda": np.zeros(n, np.float32)})
        print(f"wrote {n} noisy copies with their verdicts to {a.save_tests}")
    frac = n_pass[done] / a.perturbations
    per_object = {}
    for n in sorted(set(ds.object_name[done].tolist())):
        f = frac[ds.object_name[done] == n]
        per_object[n] = {"labeled": int(len(f)), "mean_robustness": float(f.mean()),
                         "all_passed": int((f >= 1.0).sum()), "any_passed": int((f > 0).sum())}
    counts = np.bincount(n_pass[done], minlength=a.perturbations + 1)
    rec = stamp({"dataset": str(dataset_path), "labels": str(out), "objects": a.objects, **settings,
                 "validated": int(len(sel)), "labeled": int(len(done)), "complete": bool(len(done) == len(sel)),
                 "perturbed_pass_rate": float(frac.mean()),
                 "grasps_by_passes": {str(i): int(v) for i, v in enumerate(counts)},
                 "simulate_s_this_run": sim_s, "per_object": per_object})
    write_json(a.results, rec)
    print(f"labeled {len(done)} of {len(sel)} validated grasps: perturbed pass rate {frac.mean():.3f}; grasps by "
          f"passes (0..{a.perturbations}): {counts.tolist()}; wrote {out} and {a.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
