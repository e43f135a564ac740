"""Is a synthesized candidate lost to the squeeze, or to its own initial penetration? Test it with and without.

The ``scenediffuser`` test moves every finger joint that touches the object by 0.5 rad (the squeeze) and lets the
scene settle for 200 frames before the loads; most failed candidates of the large round objects
(``ycb+master_chef_can``, ``ycb+mini_soccer_ball``, ``ycb+pitcher_base``) have already moved 2 cm or more by the end
of the settle (``sdjax.sim.failure_phases`` calls them "squeeze"). This script tests the same candidates twice, with
the protocol's squeeze and with ``squeeze_delta=0`` (the PD targets are the grasp itself), and reports per object the
pass rate and the share of candidates whose origin moves 2 cm or more during the settle under each, with the
candidates binned by their initial penetration in the simulator (C MuJoCo's deepest hand-object contact). If the
object moves off even without a squeeze, and more often the deeper the candidate starts, the solver's push out of
the initial penetration is what throws it.

Candidates: the first ``--n`` of each object's shard in ``--dataset-dir`` (the shipped dataset's, validated or not);
C MuJoCo, the objects' own pieces (as the synthesis filter), early exit.

    python evals/grasp_settle_ablation.py --n 48 --workers 2
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OBJECTS = ("ycb+master_chef_can", "ycb+mini_soccer_ball", "ycb+pitcher_base", "ycb+tomato_soup_can", "ycb+orange")
BINS_MM = (0.0, 3.0, 6.0, np.inf)


def main(argv=None) -> int:
    from sdjax.results import RESULTS_DIR, command_line, machine_name, today, write_json

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--objects", nargs="+", default=list(OBJECTS), help="library object names")
    p.add_argument("--n", type=int, default=48, help="candidates per object (the first of its shard)")
    p.add_argument("--dataset-dir", default=str(ROOT / "assets/grasps_multidex_like"),
                   help="an sdjax-synth output folder (its parts/ holds the shards)")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--out", default=str(RESULTS_DIR / "grasp_settle_ablation.json"), help="results JSON")
    a = p.parse_args(argv)

    from sdjax.data import objects
    from sdjax.robots import load_hand
    from sdjax.sim import evaluate_grasps_multi, get_protocol
    from sdjax.synth import load_shard, shard_path

    qs, idx = [], []
    for i, name in enumerate(a.objects):
        path = shard_path(a.dataset_dir, name)
        if not path.exists():
            raise SystemExit(f"grasp_settle_ablation: no shard {path} for {name!r}; pass the --dataset-dir of a "
                             f"synthesis run that made it")
        q = np.asarray(load_shard(path).qpos)[:a.n]
        qs.append(q)
        idx.append(np.full(len(q), i))
    q, idx = np.concatenate(qs), np.concatenate(idx)
    hand = load_hand("shadowhand")
    objs = objects.get_objects(a.objects)
    variants = {"squeeze": "scenediffuser", "no_squeeze": "scenediffuser:squeeze_delta=0"}
    res = {}
    for label, spec in variants.items():
        pr = get_protocol(spec)
        v = evaluate_grasps_multi(hand, objs, q, idx, protocol=pr, backend="mujoco", workers=a.workers,
                                  padded=False, early_exit=True)
        res[label] = {"pass": np.asarray(v.success, bool),
                      "moved": np.asarray(v.settle_displacement) >= pr.max_displacement,
                      "pen_mm": np.asarray(v.init_penetration) * 1e3}
        print(f"{label}: {res[label]['pass'].mean():.3f} of {len(q)} candidates pass, {res[label]['moved'].mean():.3f} "
              f"move >= 2 cm in the settle", flush=True)
    pen_mm = res["squeeze"]["pen_mm"]
    per_object = {}
    for i, name in enumerate(a.objects):
        r = idx == i
        bins = {}
        for lo, hi in zip(BINS_MM[:-1], BINS_MM[1:]):
            b = r & (pen_mm >= lo) & (pen_mm < hi)
            bins[f"{lo:g}-{hi:g}"] = {"candidates": int(b.sum()),
                                      **{f"{m}_{k}": (float(res[k][m][b].mean()) if b.any() else None)
                                         for k in variants for m in ("pass", "moved")}}
        per_object[name] = {"candidates": int(r.sum()), "init_penetration_mm_median": float(np.median(pen_mm[r])),
                            **{f"{m}_{k}": float(res[k][m][r].mean()) for k in variants for m in ("pass", "moved")},
                            "by_init_penetration_mm": bins}
        sq, no = res["squeeze"], res["no_squeeze"]
        print(f"{name}: pen median {np.median(pen_mm[r]):.1f} mm; pass with squeeze {sq['pass'][r].mean():.2f}, "
              f"without {no['pass'][r].mean():.2f}; moved >= 2 cm in the settle with squeeze "
              f"{sq['moved'][r].mean():.2f}, without {no['moved'][r].mean():.2f}")
    write_json(a.out, {"objects": list(a.objects), "candidates_per_object": a.n, "variants": variants,
                       "moved_threshold_m": float(get_protocol("scenediffuser").max_displacement),
                       "per_object": per_object, "machine": machine_name(), "command": command_line(),
                       "date": today()})
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
