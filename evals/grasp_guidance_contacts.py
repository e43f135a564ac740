"""Why penetration guidance can cost grasp success: the contacts the physics test's squeeze acts on, per lambda.

The `scenediffuser` test squeezes only the finger joints that move a hand point lying within 5 mm of the object
(reference 4.6). Guidance that pushes the fingers out of the object can also move them out of that band, and then
fewer joints close on the object. For a trained `grasp_multidex` checkpoint, this samples the unseen objects as
``sdjax-eval --exp grasp_multidex`` does (same seed, so the same rotations and noise) at each lambda and reports,
without running the physics: hand points within the squeeze band (C MuJoCo's initial state, the protocol's own
rule), the finger joints the squeeze moves, and the max penetration depth.

    python evals/grasp_guidance_contacts.py --ckpt runs/grasp_cpu --per-object 32 --lambdas 0,0.00625,0.1 \\
        --out docs/results/grasp_guidance_contacts.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def contact_stats(scene, qpos33: np.ndarray) -> dict[str, np.ndarray]:
    """Per grasp (G,): ``band_points`` (hand points within the squeeze distance of the object's surface samples) and
    ``squeezed_joints`` (finger DoF the squeeze moves), in C MuJoCo's initial state of the test."""
    from scipy.spatial import cKDTree

    from sdjax.sim._common import qpos33_to_sim
    from sdjax.sim._mujoco_backend import hand_points_world, initial_state, squeeze_signal

    tree = cKDTree(scene.obj_points)
    q30 = scene.to_sim(qpos33_to_sim(qpos33))
    out = {k: np.zeros(len(q30), int) for k in ("band_points", "squeezed_joints")}
    for i, q in enumerate(q30):
        d = initial_state(scene, q)
        p, _ = hand_points_world(scene, d)
        dist, _ = tree.query(p)
        out["band_points"][i] = int(np.sum(dist < scene.protocol.squeeze_contact_dist))
        s = squeeze_signal(scene, d, tree)  # (30,) root 6 + 24 joints
        out["squeezed_joints"][i] = int(np.sum((np.abs(s) > 1e-8) & scene.finger_mask))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ckpt", required=True, help="a grasp_multidex training directory (sdjax-train output)")
    p.add_argument("--per-object", type=int, default=32, help="grasps (random rotations) per unseen object")
    p.add_argument("--lambdas", default="0,0.00625,0.1", help="comma-separated guidance scales")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (sdjax-eval's default is 0)")
    p.add_argument("--out", default=str(ROOT / "docs/results/grasp_guidance_contacts.json"), help="results JSON")
    args = p.parse_args(argv)

    from experiments import grasp_multidex as gm
    from sdjax import train
    from sdjax.data import objects
    from sdjax.results import command_line, machine_name, today, write_json
    from sdjax.robots import build_kinematics, load_hand
    from sdjax.sim import build_grasp_scene

    try:
        lambdas = [float(v) for v in args.lambdas.split(",") if v.strip()]
    except ValueError:
        p.error(f"--lambdas: expected comma-separated numbers, got {args.lambdas!r}")
    loaded = train.load_checkpoint(args.ckpt)
    cfg = loaded.cfg
    _, names = gm._split_objects(cfg.data.split)
    hand = load_hand(cfg.data.hand)
    kin = build_kinematics(hand)
    scenes = {n: build_grasp_scene(hand, objects.get_object(n)) for n in names}
    rows = []
    for lam in lambdas:
        g = gm.sample_grasps(cfg, loaded, names, args.per_object, guidance_scale=lam, seed=args.seed)
        pen = gm.grasp_penetration(kin, g["qpos"], g["object_name"], names)
        st = {k: [] for k in ("band_points", "squeezed_joints")}
        for n in names:
            sel = g["object_name"] == n
            for k, v in contact_stats(scenes[n], g["qpos"][sel]).items():
                st[k].append(v)
        st = {k: np.concatenate(v) for k, v in st.items()}
        row = {"lambda": lam, "grasps": int(len(pen)),
               "band_points_mean": float(st["band_points"].mean()),
               "squeezed_joints_mean": float(st["squeezed_joints"].mean()),
               "no_squeezed_joint_frac": float(np.mean(st["squeezed_joints"] == 0)),
               "max_depth_mm_mean": float(1000 * np.maximum(pen, 0).mean())}
        rows.append(row)
        print(f"lambda {lam:g}: {row['band_points_mean']:.1f} hand points within the squeeze band, "
              f"{row['squeezed_joints_mean']:.2f} joints squeezed ({100 * row['no_squeezed_joint_frac']:.1f} % none), "
              f"max depth {row['max_depth_mm_mean']:.2f} mm")
    rec = {"machine": machine_name(), "date": today(), "command": command_line(), "checkpoint": args.ckpt,
           "step": loaded.step, "objects": names, "per_object": args.per_object, "seed": args.seed, "rows": rows}
    write_json(Path(args.out), rec)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
