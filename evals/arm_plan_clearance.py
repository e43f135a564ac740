"""Open-loop plan clearance of the arm planner under scene-collision guidance (issue 5's collision rate).

The closed-loop evaluation attributes each collision (``sdjax.sim.arm_rollout``): on the CPU evaluation set most
first contacts came while the tracked plan frames themselves penetrated the scene. This script isolates the plan:
one guided DDPM plan per test problem from its start state (frame 0 inpainted), no physics, for each guidance
setting, and reports how often frames 1..16 (those the closed loop tracks; frame 10 is the PD target) or the
straight chord from frame 0 to frame 10 come within 0 m of the scene. It is fast (one batched sampling per
setting), so it sweeps what the closed loop cannot afford on a CPU.

    python evals/arm_plan_clearance.py --ckpt runs/arm_small --data runs/fk2plan_evalset \
        --settings none,goal,goal+col1,goal+col1+chord4,goal+col5+chord4 --out docs/results/arm_plan_clearance.json

A setting is ``none`` (no guidance) or ``goal`` (A11, lambda 0.2) followed by ``+colS`` (collision guide, scale S)
and ``+chordK`` (K chord points, ``--collision-chord``), ``+marginM`` (metres), ``+innerN`` (N clipped collision
steps per denoising step, ``--collision-inner``), ``+tmaxT`` (the guide acts at denoising steps t <= T only,
``--collision-t-max``), ``+framesF`` (the guide acts on plan frames 1..F, ``--collision-frames``), ``+clipC``
(each guide step moves a normalised joint by at most C, ``--collision-clip``), ``+relax`` (each arm sphere's
margin drops to its clearance at the goal and the start, ``--collision-relax``). Each row also records the plan's
wall time (``plan_s``, the batch of all problems, compilation excluded), the guide's cost.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments.arm_franka import COLLISION_DEFAULTS  # noqa: E402


def parse_setting(text: str) -> dict:
    """``goal+col1+chord4`` -> dict(guidance, collision_scale, collision_chord, collision_margin)."""
    parts = text.strip().split("+")
    if parts[0] not in ("none", "goal"):
        raise ValueError(f"setting {text!r}: must start with 'none' or 'goal'")
    out = {"guidance": "none" if parts[0] == "none" else "all_frame_exp", "collision_scale": 0.0,
           **COLLISION_DEFAULTS}
    keys = {"col": "collision_scale", "chord": "collision_chord", "margin": "collision_margin",
            "inner": "collision_inner", "tmax": "collision_t_max", "frames": "collision_frames",
            "clip": "collision_clip"}
    for p in parts[1:]:
        if p == "relax":
            out["collision_relax"] = True
            continue
        m = re.fullmatch(f"({'|'.join(keys)})([0-9.]+)", p)
        if not m:
            raise ValueError(f"setting {text!r}: unknown part {p!r} (expected colS, chordK, marginM, innerN, "
                             "tmaxT, framesF, clipC or relax)")
        key = keys[m[1]]
        real = isinstance(out[key], float)  # the type of the option's default
        try:
            out[key] = float(m[2]) if real else int(m[2])
        except ValueError:
            raise ValueError(f"setting {text!r}: {p!r} needs {'a number' if real else 'an integer'}")
    if out["collision_chord"] and not out["collision_scale"]:
        raise ValueError(f"setting {text!r}: chord points need a collision guide (+colS)")
    return out


def chord_clearance(model, primitives, q: np.ndarray, frame: int = 10, points: int = 8) -> np.ndarray:
    """(C,) min clearance (m) over ``points`` configurations inside the joint-space segment q[:, 0] -> q[:, frame]."""
    import jax.numpy as jnp

    from sdjax.data import fk2plan
    from sdjax.data import tabletop as tt

    clearance = fk2plan.make_clearance_fn(model)
    s = np.arange(1, points + 1, dtype=np.float32)[:, None] / (points + 1)
    out = []
    for c, prim in enumerate(primitives):
        qs = q[c, 0][None] + s * (q[c, frame] - q[c, 0])[None]
        g = {k: jnp.asarray(v) for k, v in tt.scene_arrays(prim).items()}
        out.append(float(np.min(np.asarray(clearance(g, jnp.asarray(qs, jnp.float32))))))
    return np.asarray(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ckpt", required=True, help="an arm_franka training directory (sdjax-train output)")
    p.add_argument("--data", default=None, help="FK2Plan data directory with the test problems (default: the "
                                                  "checkpoint's data.data_dir)")
    p.add_argument("--cases-per-scene", type=int, default=16, help="test problems per unseen scene")
    p.add_argument("--settings", default="none,goal,goal+col1,goal+col1+chord4",
                   help="comma-separated guidance settings (see the module docstring)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument("--out", default=str(ROOT / "docs/results/arm_plan_clearance.json"), help="results JSON")
    args = p.parse_args(argv)
    try:
        settings = [(s.strip(), parse_setting(s)) for s in args.settings.split(",") if s.strip()]
    except ValueError as e:
        p.error(f"--settings: {e}")

    from experiments import arm_franka as af
    from sdjax import train
    from sdjax.data import fk2plan
    from sdjax.results import command_line, machine_name, today, write_json
    from sdjax.robots import franka

    loaded = train.load_checkpoint(args.ckpt)
    cfg = loaded.cfg
    if args.data:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, data_dir=args.data))
    data = fk2plan.load_fk2plan(cfg.data.data_dir)
    sids, q0, qg = af.test_cases(data, cfg.data.n_train_scenes, args.cases_per_scene)
    model = franka.load_franka()
    prims = [data.primitives[s] for s in sids]
    rows = []
    for label, kw in settings:
        res = af.plan_motions(cfg, loaded, data, sids, q0, qg, seed=args.seed, **kw)
        near = res["min_clearance_near"]
        chord = chord_clearance(model, prims, res["qpos"])
        row = {"setting": label, **kw, "plans": int(len(near)),
               "near_collided": float(np.mean(near < 0)), "chord_collided": float(np.mean(chord < 0)),
               "near_or_chord_collided": float(np.mean((near < 0) | (chord < 0))),
               "near_clearance_median_m": float(np.median(near)), "plan_collided": float(np.mean(res["collided"])),
               "final_dist_mean_rad": float(np.mean(res["final_dist"])), "plan_s": float(res["plan_s"]),
               "compile_s": float(res["compile_s"])}
        rows.append(row)
        print(f"{label:>22}: frames 1-16 in collision {100 * row['near_collided']:.1f} %, chord 0->10 "
              f"{100 * row['chord_collided']:.1f} %, either {100 * row['near_or_chord_collided']:.1f} %, median "
              f"clearance {100 * row['near_clearance_median_m']:.1f} cm, whole plan {100 * row['plan_collided']:.1f} %,"
              f" last frame to goal {row['final_dist_mean_rad']:.2f} rad, plan {row['plan_s']:.1f} s")
    rec = {"machine": machine_name(), "date": today(), "command": command_line(), "checkpoint": args.ckpt,
           "step": loaded.step, "data": cfg.data.data_dir, "cases": int(len(sids)), "scenes": int(len(set(sids))),
           "seed": args.seed, "rows": rows}
    write_json(Path(args.out), rec)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
