"""How deep do the hands of a grasp dataset's validated grasps sit in their objects? The numbers behind
``sdjax-train --exp grasp_multidex --data.max_penetration_mm``.

For every grasp that passed the ``scenediffuser`` test, the max depth of the hand's surface points inside the object
(``experiments.grasp_multidex.training_penetration_mm``, object frame) by both rules of ``--data.penetration_rule``:
``sdf`` (the object's signed distance field) and ``nearest_point`` (the paper's metric, against the library's 4096
object points, which overstates the depth at the edges of flat-faced objects): percentiles, and for each limit the
fraction and number of grasps a training run with ``--data.max_penetration_mm LIMIT`` keeps, overall and of the
worst-kept object. The record's top level is the rule ``--rule`` (default sdf); ``by_rule`` holds both.

    python evals/grasp_data_penetration.py --dataset runs/data/multidex_like/grasps.npz

Writes ``docs/results/grasp_data_penetration.json`` (``--out``) and prints a table.
"""

from __future__ import annotations

import argparse

import numpy as np

from sdjax.results import RESULTS_DIR, stamp, write_json

LIMITS = (5.0, 10.0, 15.0, 20.0)
PERCENTILES = (10, 25, 50, 75, 90)


def penetration_table(pen_mm: np.ndarray, names: np.ndarray, limits=LIMITS) -> list[dict]:
    """Per limit: grasps kept (fraction, count) and the smallest count kept on one object."""
    rows = []
    for lim in limits:
        keep = pen_mm <= lim
        per = [int(keep[names == n].sum()) for n in sorted(set(names.tolist()))]
        rows.append({"limit_mm": float(lim), "kept": float(keep.mean()), "grasps_kept": int(keep.sum()),
                     "min_kept_per_object": min(per), "objects_with_none": int(sum(k == 0 for k in per))})
    return rows


def merge_sdf_depth(path, rec: dict) -> dict:
    """Write ``rec`` 's SDF mean depth (mm) as ``penetration_sdf_mm`` into a dataset results file (top level, and its
    preset's entry), with the command that measured it; the file must describe the same validated grasps."""
    from sdjax.results import read_json

    res = read_json(path, default=None)
    if not res:
        raise SystemExit(f"--merge-into: {path} is not a results file (write it with sdjax-synth --results)")
    if res.get("grasps_total") != rec["grasps"]:
        raise SystemExit(f"--merge-into: {path} describes {res.get('grasps_total')} validated grasps, the dataset "
                         f"{rec['dataset']} has {rec['grasps']}: not the same dataset")
    val = {"penetration_sdf_mm": rec["by_rule"]["sdf"]["mean_mm"], "penetration_sdf_command": rec.get("command")}
    res.update(val)
    if res.get("preset") in res.get("presets", {}):
        res["presets"][res["preset"]].update(val)
    write_json(path, res)
    return res


def main(argv=None) -> int:
    import experiments

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="runs/data/multidex_like/grasps.npz", help="sdjax grasp dataset (npz)")
    p.add_argument("--limits", default=",".join(f"{v:g}" for v in LIMITS), help="comma-separated limits, mm")
    p.add_argument("--rule", default="sdf", choices=("sdf", "nearest_point"),
                   help="the depth rule of the record's top level and printed table (both are in by_rule)")
    p.add_argument("--out", default=str(RESULTS_DIR / "grasp_data_penetration.json"), help="JSON output")
    p.add_argument("--merge-into", default=None, metavar="JSON",
                   help="also write the SDF mean depth as penetration_sdf_mm into this dataset results file "
                        "(docs/results/grasp_data.json), whose grasps_total must be this dataset's validated count")
    a = p.parse_args(argv)
    mod = experiments.get("grasp_multidex")
    cfg = experiments.load_config("grasp_multidex", None, {"data.dataset": a.dataset})
    ds = mod.load_grasps(cfg.data)
    rows = np.ones(len(ds.qpos), bool) if ds.success_scenediffuser is None else ds.success_scenediffuser.astype(bool)
    if not rows.any():
        raise SystemExit(f"grasp_data_penetration: {a.dataset} has no validated grasps")
    names = ds.object_name[rows]
    limits = [float(v) for v in a.limits.split(",") if v.strip()]
    by_rule = {}
    for rule in ("sdf", "nearest_point"):
        pen = mod.training_penetration_mm(cfg.data, ds, rows, rule=rule)[rows]
        by_rule[rule] = {"mean_mm": float(pen.mean()),
                         "percentiles_mm": {str(q): float(v)
                                            for q, v in zip(PERCENTILES, np.percentile(pen, PERCENTILES))},
                         "limits": penetration_table(pen, names, limits)}
    rec = stamp({"dataset": a.dataset, "grasps": int(rows.sum()), "objects": len(set(names.tolist())),
                 "rule": a.rule, **by_rule[a.rule], "by_rule": by_rule})
    write_json(a.out, rec)
    if a.merge_into:
        merge_sdf_depth(a.merge_into, rec)
        print(f"merged penetration_sdf_mm {rec['by_rule']['sdf']['mean_mm']:.2f} into {a.merge_into}")
    other = by_rule["nearest_point" if a.rule == "sdf" else "sdf"]
    print(f"{rec['grasps']} validated grasps on {rec['objects']} objects, depth by {a.rule}: mean {rec['mean_mm']:.1f} "
          f"mm (by the other rule {other['mean_mm']:.1f} mm), "
          "percentiles " + ", ".join(f"{q}: {v:.1f}" for q, v in rec["percentiles_mm"].items()) + " mm")
    print("limit (mm) | kept | grasps | min per object | objects with none")
    for r in rec["limits"]:
        print(f"{r['limit_mm']:g} | {r['kept']:.3f} | {r['grasps_kept']} | {r['min_kept_per_object']} | "
              f"{r['objects_with_none']}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
