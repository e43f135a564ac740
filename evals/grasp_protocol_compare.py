"""The same grasps under two or more grasp-test protocols: success, paired verdicts, diversity and penetration.

Each GRASPS_FILE (an ``sdjax-eval grasp`` grasps file: qpos + object_name [+ object_rot_mat], e.g. the kept samples
of a model in ``docs/results/grasp_samples/``) is tested under every protocol of ``--protocols`` in C MuJoCo, the
same way ``sdjax-eval grasp --sim mujoco`` tests it. The first protocol is the reference: for each other one the
record counts the grasps that pass under both, under the reference only and under the other only, and the change of
each object's success rate.

    python evals/grasp_protocol_compare.py docs/results/grasp_samples/samples_unseen_step99210_refine_rerank8_lam0.npz \\
        --protocols scenediffuser,scenediffuser_rigid --workers 2 --out docs/results/grasp_protocol_compare.json

Results (``--out``): {machine, command, date, protocols, files: [{grasps_file, grasps, rows: [{protocol, seconds,
success, diversity_rad, penetration_mm, per_object: {name: success}}], paired: [{protocol, both, reference_only,
other_only, neither}]}]} (the paired counts are fractions of the file's grasps).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    from sdjax import results
    from sdjax.cli.eval_grasp import evaluate_file

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grasps_files", nargs="+", metavar="GRASPS_FILE", help="grasps files (npz or res_diffuser.pkl)")
    p.add_argument("--protocols", default="scenediffuser,scenediffuser_rigid",
                   help="comma-separated protocol presets or variants (sdjax.sim.get_protocol); the first is the "
                        "reference of the paired counts")
    p.add_argument("--workers", type=int, default=2, help="C MuJoCo processes")
    p.add_argument("--out", default=None, help="optional JSON results file")
    a = p.parse_args(argv)
    protocols = [x for x in a.protocols.split(",") if x]
    if len(protocols) < 2:
        raise SystemExit(f"--protocols: give at least two (the first is the reference), got {a.protocols!r}")
    files = []
    for path in a.grasps_files:
        recs = []
        for proto in protocols:
            ns = argparse.Namespace(grasps_file=path, objects=None, protocol=proto, mjx_impl="jax", hand="shadowhand",
                                    object_mesh=None, shared_programs="off", sim="mujoco", workers=a.workers,
                                    joint_stats=None)
            recs.append(evaluate_file(ns))
            m = recs[-1]["metrics"]
            print(f"{Path(path).name}: {proto}: success {m['success_rate']:.3f} of {m['n']}, diversity "
                  f"{m['diversity_rad']:.3f} rad, penetration {m['penetration_mm']:.2f} mm "
                  f"({recs[-1]['seconds']:.0f} s)", flush=True)
        ref = np.asarray(recs[0]["grasps"]["success"])
        rows = [{"protocol": proto, "seconds": r["seconds"], "success": r["metrics"]["success_rate"],
                 "diversity_rad": r["metrics"]["diversity_rad"], "penetration_mm": r["metrics"]["penetration_mm"],
                 "per_object": {k: v["success_rate"] for k, v in r["metrics"]["per_object"].items()}}
                for proto, r in zip(protocols, recs)]
        paired = []
        for proto, r in zip(protocols[1:], recs[1:]):
            s = np.asarray(r["grasps"]["success"])
            paired.append({"protocol": proto, "both": float(np.mean(ref & s)), "reference_only": float(np.mean(ref & ~s)),
                           "other_only": float(np.mean(~ref & s)), "neither": float(np.mean(~ref & ~s))})
        files.append({"grasps_file": path, "grasps": int(len(ref)), "rows": rows, "paired": paired})
    if a.out:
        results.write_json(a.out, results.stamp({"protocols": protocols, "files": files}))
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
