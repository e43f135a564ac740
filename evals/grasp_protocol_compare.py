"""The same grasps under two or more grasp-test protocols: success, paired verdicts, diversity and penetration.

Each GRASPS_FILE (an ``sdjax-eval grasp`` grasps file: qpos + object_name [+ object_rot_mat], e.g. the kept samples
of a model in ``docs/results/grasp_samples/``) is tested under every protocol of ``--protocols`` in C MuJoCo, the
same way ``sdjax-eval grasp --sim mujoco`` tests it. The first protocol is the reference: for each other one the
record counts the grasps that pass under both, under the reference only and under the other only, and the change of
each object's success rate.

    python evals/grasp_protocol_compare.py docs/results/grasp_samples/samples_seen_refine_rerank4_step99210.npz \\
        --protocols scenediffuser,scenediffuser_rigid --workers 2 --out docs/results/grasp_protocol_compare.json
    python evals/grasp_protocol_compare.py assets/grasps_multidex_like/grasps.npz --first 48 \\
        --objects ycb+master_chef_can,ycb+mini_soccer_ball,ycb+pitcher_base  # the first 48 candidates of each

Results (``--out``): {machine, command, date, protocols, files: [{grasps_file, grasps, rows: [{protocol, seconds,
success, diversity_rad, penetration_mm, per_object: {name: success}}], paired: [{protocol, both, reference_only,
other_only, neither}]}]} (the paired counts are fractions of the file's grasps).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def first_per_object(path: str, objects: str | None, n: int, out_dir: str) -> str:
    """A grasps file in ``out_dir`` with the first ``n`` rows of each object (of ``objects``, default all) of
    ``path``."""
    with np.load(path, allow_pickle=False) as z:
        names = z["object_name"].astype(str)
        wanted = objects.split(",") if objects else list(dict.fromkeys(names.tolist()))
        missing = sorted(set(wanted) - set(names.tolist()))
        if missing:
            raise SystemExit(f"--objects: {missing} not in {path}")
        rows = np.concatenate([np.where(names == o)[0][:n] for o in wanted])
        keep = {k: z[k][rows] for k in ("qpos", "object_name", "object_rot_mat") if k in z.files}
    out = Path(out_dir) / Path(path).name
    np.savez(out, **keep)
    return str(out)


def main(argv=None) -> int:
    from sdjax import results

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grasps_files", nargs="+", metavar="GRASPS_FILE", help="grasps files (npz or res_diffuser.pkl)")
    p.add_argument("--protocols", default="scenediffuser,scenediffuser_rigid",
                   help="comma-separated protocol presets or variants (sdjax.sim.get_protocol); the first is the "
                        "reference of the paired counts")
    p.add_argument("--objects", default=None, help="comma-separated objects to keep (default: all of each file)")
    p.add_argument("--first", type=int, default=None,
                   help="keep only the first N grasps of each object (e.g. of a synthesized dataset's candidates)")
    p.add_argument("--workers", type=int, default=2, help="C MuJoCo processes")
    p.add_argument("--out", default=None, help="optional JSON results file")
    a = p.parse_args(argv)
    protocols = [x for x in a.protocols.split(",") if x]
    if len(protocols) < 2:
        raise SystemExit(f"--protocols: give at least two (the first is the reference), got {a.protocols!r}")
    files = []
    for src in a.grasps_files:
        with tempfile.TemporaryDirectory(prefix="sdjax_compare_") as tmp:
            path = src if a.first is None else first_per_object(src, a.objects, a.first, tmp)
            files.append(compare_file(src, path, protocols, a))
    if a.out:
        results.write_json(a.out, results.stamp({"protocols": protocols, "files": files}))
        print(f"wrote {a.out}")
    return 0


def compare_file(src: str, path: str, protocols: list[str], a) -> dict:
    """One grasps file (``src``, read from ``path``) under every protocol: its ``files`` entry of the record."""
    from sdjax.cli.eval_grasp import evaluate_file

    recs = []
    for proto in protocols:
        ns = argparse.Namespace(grasps_file=path, objects=a.objects, protocol=proto, mjx_impl="jax",
                                hand="shadowhand", object_mesh=None, shared_programs="off", sim="mujoco",
                                workers=a.workers, joint_stats=None)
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
        paired.append({"protocol": proto, "both": float(np.mean(ref & s)),
                       "reference_only": float(np.mean(ref & ~s)), "other_only": float(np.mean(~ref & s)),
                       "neither": float(np.mean(~ref & ~s))})
    return {"grasps_file": src, "grasps": int(len(ref)), "rows": rows, "paired": paired, "objects": a.objects,
            "first": a.first}


if __name__ == "__main__":
    sys.exit(main())
