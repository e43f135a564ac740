"""Verdict agreement between two ``sdjax-eval grasp`` records of the same grasps file (e.g. MJX vs C MuJoCo).

``sdjax-eval grasp`` writes each grasp's verdict (``grasps.success``, in file order after ``--objects``). Given two
such records of the same grasps, this script reports the share of identical verdicts overall and per object, both
success rates, and the two kinds of disagreement, then merges a row into ``--out``:

    python evals/grasp_backend_agreement.py docs/results/grasp_eval_rigid_mjx_h200_1piece.json \
        docs/results/grasp_eval_rigid_mujoco_cpu_1piece.json --out docs/results/grasp_backend_agreement.json

Results (``--out``): {rows: [{a, b, sim_a, sim_b, machine_a, machine_b, protocol, grasps, agreement, success_a,
success_b, a_only, b_only, seconds_a, seconds_b, per_object: {name: {grasps, agreement, success_a, success_b}},
command_a, command_b (the records' commands), command, date}]}, merged by (a, b).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def compare(a: dict, b: dict) -> dict:
    """Agreement of two ``sdjax-eval grasp`` records; raises ValueError when they are not of the same grasps."""
    ga, gb = a["grasps"], b["grasps"]
    if ga["object_name"] != gb["object_name"]:
        raise ValueError("the two records are not of the same grasps (object names differ, row by row); run both "
                         "on the same grasps file with the same --objects")
    if a["protocol"] != b["protocol"]:
        raise ValueError(f"the records are of different protocols ({a['protocol']!r}, {b['protocol']!r})")
    sa, sb = np.asarray(ga["success"], bool), np.asarray(gb["success"], bool)
    names = np.asarray(ga["object_name"])
    per = {}
    for n in dict.fromkeys(names.tolist()):
        m = names == n
        per[n] = dict(grasps=int(m.sum()), agreement=float((sa[m] == sb[m]).mean()), success_a=float(sa[m].mean()),
                      success_b=float(sb[m].mean()))
    return dict(sim_a=a["sim"], sim_b=b["sim"], machine_a=a.get("machine"), machine_b=b.get("machine"),
                protocol=a["protocol"], grasps=int(sa.size), agreement=float((sa == sb).mean()),
                success_a=float(sa.mean()), success_b=float(sb.mean()), a_only=float((sa & ~sb).mean()),
                b_only=float((~sa & sb).mean()), seconds_a=a.get("seconds"), seconds_b=b.get("seconds"), per_object=per,
                command_a=a.get("command"), command_b=b.get("command"))


def main(argv=None) -> int:
    from sdjax import results

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("a", help="first sdjax-eval grasp record (JSON)")
    p.add_argument("b", help="second sdjax-eval grasp record (JSON) of the same grasps")
    p.add_argument("--out", default=str(ROOT / "docs" / "results" / "grasp_backend_agreement.json"))
    args = p.parse_args(argv)
    missing = [f for f in (args.a, args.b) if not Path(f).is_file()]
    if missing:
        sys.exit(f"grasp_backend_agreement: no such record {missing[0]!r} (write it with sdjax-eval grasp --out)")
    try:
        row = compare(results.read_json(args.a), results.read_json(args.b))
    except (ValueError, KeyError) as e:
        sys.exit(f"grasp_backend_agreement: {e}")
    row = results.stamp(dict(a=Path(args.a).name, b=Path(args.b).name, **row))
    print(f"{row['protocol']}: {row['sim_a']} ({row['machine_a']}) vs {row['sim_b']} ({row['machine_b']}), "
          f"{row['grasps']} grasps: agreement {row['agreement']:.3f}; success {row['success_a']:.3f} vs "
          f"{row['success_b']:.3f}")
    for n, r in row["per_object"].items():
        print(f"  {n:32s} {r['grasps']:4d}  agreement {r['agreement']:.3f}  success {r['success_a']:.3f} / "
              f"{r['success_b']:.3f}")
    old = results.read_json(args.out, default={}) or {}
    rows = [r for r in old.get("rows", []) if (r.get("a"), r.get("b")) != (row["a"], row["b"])] + [row]
    results.write_json(args.out, {"rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
