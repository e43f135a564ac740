"""How much of the scene-point term does pose guidance need? Sweep its weight on one pose_scenes checkpoint.

The paper's guidance (A6 collision + A7 contact) penalises body vertices inside the room SDF; the paper's
non-collision score counts room points inside the body. The sdjax scene-point term
(:func:`sdjax.tasks.human.scene_penetration_loss`) penalises what that score counts. This script samples the unseen
test rooms once without guidance and once per weight (weight 0 = the paper's guidance, the same keys throughout)
and tabulates non-collision (both sides), contact and diversity, so the weight trade-off is measured, not guessed.

    sdjax-train --exp pose_scenes --preset cpu --out runs/pose_cpu --train.steps 900
    python evals/pose_guidance_sweep.py --ckpt runs/pose_cpu --weights 0,0.1,0.3 --samples 250

Appends to ``docs/results/pose_guidance_sweep.json`` (``--out``; a list of runs) and prints a markdown table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sdjax.results import RESULTS_DIR, append_runs, command_line, machine_name, today

from experiments.pose_scenes import SWEEP_KEYS as KEYS
from experiments.pose_scenes import render_sweep


def sweep_rows(evaluate, weights, base_args: dict) -> tuple[dict, list[dict]]:
    """(unguided metrics, one row per weight) from ``evaluate(namespace) -> pose_scenes result dict``."""
    unguided, rows = None, []
    for w in weights:
        res = evaluate(argparse.Namespace(**base_args, scene_point_weight=float(w)))
        if unguided is None:
            unguided = {k: res["without_guidance"][k] for k in KEYS}
        rows.append({"scene_point_weight": float(w), **{k: res["with_guidance"][k] for k in KEYS}})
    return unguided, rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ckpt", required=True, help="a pose_scenes training output directory (holds checkpoints/)")
    p.add_argument("--weights", default="0,0.1,0.3", help="comma-separated scene-point weights (0 = paper)")
    p.add_argument("--samples", type=int, default=250, help="samples per test room and setting")
    p.add_argument("--sample-batch", type=int, default=250, help="samples per sampler call")
    p.add_argument("--near-points", type=int, default=2048, help="room points the scene-point term looks at")
    p.add_argument("--max-rooms", type=int, default=0, help="first N test rooms (0 = all)")
    p.add_argument("--sdf-dim", type=int, default=0,
                   help="nodes per axis of the room SDF grid (guidance and non_collision_sdf); 0 = the checkpoint's")
    p.add_argument("--out", default=str(RESULTS_DIR / "pose_guidance_sweep.json"))
    a = p.parse_args(argv)
    weights = [float(w) for w in a.weights.split(",") if w.strip()]
    if not weights or min(weights) < 0:
        p.error(f"--weights: expected non-negative numbers, got {a.weights!r}")

    from experiments import pose_scenes
    from sdjax import train
    from sdjax.tasks.human import HumanGuidanceWeights

    loaded = train.load_checkpoint(a.ckpt)
    if loaded.cfg.name != "pose_scenes":
        p.error(f"--ckpt {a.ckpt} holds experiment {loaded.cfg.name!r}, not pose_scenes")
    if a.sdf_dim:
        import dataclasses

        loaded = dataclasses.replace(loaded, cfg=dataclasses.replace(
            loaded.cfg, data=dataclasses.replace(loaded.cfg.data, sdf_dim=a.sdf_dim)))
    paper = HumanGuidanceWeights()  # the paper's lambda 2.5 and alphas; only the scene-point weight is swept
    base = dict(samples=a.samples, sample_batch=a.sample_batch, scale=2.5, collision_weight=paper.collision,
                contact_weight=paper.contact, near_points=a.near_points, max_rooms=a.max_rooms, seed=0, results=False)
    unguided, rows = sweep_rows(lambda ns: pose_scenes.evaluate(loaded.cfg, loaded, ns), weights, base)
    rec = {"checkpoint": a.ckpt, "train_step": int(loaded.step), "samples_per_room": a.samples,
           "near_points": a.near_points, "sdf_dim": int(loaded.cfg.data.sdf_dim), "scale": base["scale"],
           "alpha_collision": base["collision_weight"], "alpha_contact": base["contact_weight"],
           "without_guidance": unguided, "rows": rows, "machine": machine_name(), "command": command_line(),
           "date": today()}
    # one run per (checkpoint, step, grid, samples): a rerun replaces its own row, other settings stay
    append_runs(Path(a.out), [rec], key=("checkpoint", "train_step", "sdf_dim", "samples_per_room"))
    print(render_sweep(rec))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
