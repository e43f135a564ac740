"""How precise must a grasp be to pass the physics test? Pass rate of a dataset's validated grasps under Gaussian
noise on the hand's translation and finger joints, in the C MuJoCo test (protocol ``scenediffuser``) that validated
them: on the padded scenes of ``sdjax-eval`` (default) or on the objects' own pieces, the synthesis filter's
geometry (``--unpadded``).

A generative model reproduces its training grasps only up to some error; if grasps that passed stop passing under
errors of a few millimetres or a few hundredths of a radian, the model's success rate is bounded by its precision
rather than by what it learned of the grasp distribution (issue 4).

    python evals/grasp_data_robustness.py --per-object 4 --workers 2

With ``--refine-steps N`` every perturbed grasp is also tested after the test-time refinement of
``sdjax-eval --refine-steps`` (``sdjax.synth.refine_grasps``), so the table shows how much of the lost pass rate
refinement wins back:

    python evals/grasp_data_robustness.py --per-object 4 --workers 2 --refine-steps 60 \
        --out docs/results/grasp_data_robustness_refine.json

Noise levels: level L adds std ``L * trans_mm`` (mm) to each translation axis and ``L * joint_rad`` (rad) to each
of the 22 finger joints (``sdjax.sim._handmade.perturb_grasps``); the wrist and the hand's rotation are unchanged.
Writes ``docs/results/grasp_data_robustness.json`` (``--out``) and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from sdjax.results import RESULTS_DIR, stamp, write_json


def pick_rows(names: np.ndarray, ok: np.ndarray, per_object: int, seed: int) -> np.ndarray:
    """Indices of up to ``per_object`` validated rows of each object (drawn without replacement), sorted by object."""
    rng = np.random.default_rng(seed)
    out = []
    for n in sorted(set(names[ok].tolist())):
        rows = np.flatnonzero(ok & (names == n))
        out.append(rng.choice(rows, size=min(per_object, len(rows)), replace=False))
    return np.concatenate(out) if out else np.zeros(0, int)


def pass_table(success: np.ndarray, level_of: np.ndarray, levels, trans_mm: float, joint_rad: float,
               refined: np.ndarray | None = None) -> list[dict]:
    """One row per noise level: its stds and the pass rate of its rows (and, given ``refined`` verdicts of the same
    rows after refinement, ``pass_rate_refined``)."""
    rows = []
    for L in levels:
        m = level_of == L
        r = {"level": float(L), "trans_std_mm": float(L * trans_mm), "joint_std_rad": float(L * joint_rad),
             "grasps": int(m.sum()), "pass_rate": float(success[m].mean())}
        if refined is not None:
            r["pass_rate_refined"] = float(refined[m].mean())
        rows.append(r)
    return rows


def main(argv=None) -> int:
    import experiments
    from sdjax.robots import load_hand
    from sdjax.sim._handmade import perturb_grasps

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="runs/data/multidex_like/grasps.npz",
                   help="sdjax grasp dataset (npz); the shipped one when this path is missing")
    p.add_argument("--per-object", type=int, default=4, help="validated grasps drawn per object")
    p.add_argument("--levels", default="0,1,2,4", help="comma-separated noise levels (multiples of the stds below)")
    p.add_argument("--trans-mm", type=float, default=2.0, help="translation noise std per level, mm")
    p.add_argument("--joint-rad", type=float, default=0.05, help="finger joint noise std per level, rad")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--unpadded", action="store_true",
                   help="test the objects' own collision pieces (the geometry `sdjax-synth --sim mujoco` validated "
                        "on) instead of the evaluation's padded scenes")
    mod = experiments.get("grasp_multidex")
    mod.add_refine_arguments(p)  # --refine-steps N: also test every perturbed grasp after the refinement
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS_DIR / "grasp_data_robustness.json"), help="JSON output")
    a = p.parse_args(argv)
    levels = [float(v) for v in a.levels.split(",") if v.strip()]
    if not levels or min(levels) < 0:
        raise SystemExit(f"grasp_data_robustness: --levels needs non-negative numbers, got {a.levels!r}")

    cfg = experiments.load_config("grasp_multidex", None, {"data.dataset": a.dataset})
    ds = mod.load_grasps(cfg.data)
    ok = np.ones(len(ds.qpos), bool) if ds.success_scenediffuser is None else ds.success_scenediffuser.astype(bool)
    rows = pick_rows(ds.object_name, ok, a.per_object, a.seed)
    if not len(rows):
        raise SystemExit(f"grasp_data_robustness: {a.dataset} has no validated grasps")
    K = len(rows)
    q = perturb_grasps(ds.qpos[rows], K * len(levels), a.seed, trans_scale=a.trans_mm / 1000.0,
                       joint_scale=a.joint_rad, levels=levels)
    level_of = np.repeat(np.asarray(levels), K)
    names = np.tile(ds.object_name[rows], len(levels))
    objs = sorted(set(names.tolist()))
    rcfg = mod.refine_config(a)
    extra: dict = {}
    if rcfg is not None:
        timing: dict = {}
        q_ref = mod.refine_sampled(cfg, {"qpos": q, "object_name": names}, objs, rcfg, timing)["qpos"]
        extra = {"refine": dataclasses.asdict(rcfg), "refine_s": timing["refine_s"],
                 "refine_moved_mm": float(1000 * np.linalg.norm(q_ref[:, :3] - q[:, :3], axis=1).mean()),
                 "refine_moved_rad": float(np.abs(q_ref[:, 9:] - q[:, 9:]).mean())}
        print(f"refined {len(q)} grasps in {timing['refine_s']:.1f} s: translation moved "
              f"{extra['refine_moved_mm']:.2f} mm, joints {extra['refine_moved_rad']:.3f} rad on average")
        q_test, names_test = np.concatenate([q, q_ref]), np.concatenate([names, names])
    else:
        q_test, names_test = q, names
    print(f"{K} validated grasps on {len(objs)} objects x {len(levels)} noise levels = {len(q_test)} physics "
          "tests ...")
    success, secs = mod.physics_test(load_hand(cfg.data.hand), objs, q_test, names_test, "scenediffuser", "mujoco",
                                     workers=a.workers, early_exit=True, padded=not a.unpadded)
    success = np.asarray(success, bool)
    refined = success[len(q):] if rcfg is not None else None
    table = pass_table(success[:len(q)], level_of, levels, a.trans_mm, a.joint_rad, refined)
    rec = stamp({"dataset": a.dataset, "grasps": K, "objects": len(objs), "per_object": a.per_object,
                 "protocol": "scenediffuser", "backend": "mujoco", "padded": not a.unpadded, "seed": a.seed,
                 "simulate_s": secs, **extra,
                 "levels": table})
    write_json(a.out, rec)
    print("level | translation std (mm) | finger joint std (rad) | grasps | pass rate"
          + (" | refined" if refined is not None else ""))
    for r in table:
        print(f"{r['level']:g} | {r['trans_std_mm']:.1f} | {r['joint_std_rad']:.3f} | {r['grasps']} | "
              f"{100 * r['pass_rate']:.1f} %" + (f" | {100 * r['pass_rate_refined']:.1f} %"
                                                  if "pass_rate_refined" in r else ""))
    print(f"{len(q_test)} tests in {secs:.1f} s; wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
