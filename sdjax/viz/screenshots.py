"""Write the viewer screenshots under ``docs/img/viewer_<task>.png`` (headless Chromium, offline).

    python -m sdjax.viz.screenshots grasps [--file samples.npz] [--out docs/img]

Without ``--file`` a small demonstration result is built from the real models (a Shadow hand placed palm-first
next to YCB objects by a fixed rule, verdicts from the rule's own penetration depth: it shows the viewer, not a
trained model). For ``path`` the demo is dataset paths of a procedural indoor scene (:func:`demo_paths`), for
``arm`` OMPL trajectories of a tabletop scene (:func:`demo_arm`), for ``pose`` generator poses in a furnished room
(:func:`demo_pose`).
With ``--file`` the given result is shown instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from sdjax.viz import assets

DEMO_OBJECTS = ("006_mustard_bottle", "010_potted_meat_can", "025_mug")


def demo_grasps(objects=DEMO_OBJECTS, per_object: int = 3, seed: int = 0, hand: str = "shadowhand") -> dict:
    """A grasps result for the viewer demo: the palm faces each object from a seeded random side.

    The hand root frame has +z towards the fingers and -y as the palm normal (sdjax.robots). For a side direction
    u (horizontal), the root is rotated so -y = -u and +z (fingers) is the horizontal tangent, then moved so the
    palm centre lies at ``r + 1.5 cm`` from the object centre, where ``r`` is the object's horizontal extent along u. Joints: a seeded
    curl between 20 % and 50 % of each joint's range. The denoising ``trajectory`` interpolates from a far,
    open hand to the final one (for the scrub slider). ``success`` is "no hand point deeper than 5 mm".
    """
    from sdjax.viz._grasp_scene import surface_depth

    rng = np.random.default_rng(seed)
    hg = assets.hand_geometry(hand)
    lo, hi = hg.hand.lower, hg.hand.upper
    palm_id = hg.link_body[list(hg.hand.link_names).index("palm")] if "palm" in hg.hand.link_names else hg.link_body[2]
    import mujoco

    d = mujoco.MjData(hg.model)
    d.qpos[:] = hg.model_qpos(np.clip(np.zeros(24), lo, hi))
    mujoco.mj_kinematics(hg.model, d)
    palm_root = np.array(d.xpos[palm_id]) + np.array([0.0, -0.02, 0.03])  # palm surface, a bit towards the fingers
    qs, names, trajs = [], [], []
    for name in objects:
        v, _ = assets.object_mesh(name)
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        for _ in range(per_object):
            a = rng.uniform(0, 2 * np.pi)
            u = np.array([np.cos(a), np.sin(a), 0.0])
            z = np.array([-np.sin(a), np.cos(a), 0.0])  # fingers along the horizontal tangent: they wrap
            y = u
            x = np.cross(y, z)
            R = np.stack([x, y, z], axis=1)
            r = float(np.max((v[:, :2] - centre[:2]) @ u[:2]))
            target = centre + (r + 0.015) * u + np.array([0, 0, rng.uniform(-0.02, 0.02)])
            t = target - R @ palm_root
            q = lo + (hi - lo) * rng.uniform(0.2, 0.5, size=24)
            q[:2] = 0.0
            qpos = np.concatenate([t, R[:, 0], R[:, 1], q])
            S = 8
            w = np.linspace(1.0, 0.0, S)[:, None]
            t_ur = R.T @ t
            t_far = R.T @ (t + 0.15 * u)
            traj = np.concatenate([w * t_far + (1 - w) * t_ur, (1 - w) * q[None] + w * np.clip(0, lo, hi)[None]], 1)
            qs.append(qpos)
            names.append(name)
            trajs.append(traj)
    qpos = np.asarray(qs)
    pen = np.array([max(0.0, -float(surface_depth(n, hg.surface_points(q)[0]).min())) * 1000 for n, q in
                    zip(names, qpos)])
    return {"kind": np.array("grasps"), "qpos": qpos, "object_name": np.array(names), "success": pen < 5.0,
            "penetration_mm": pen, "trajectory": np.asarray(trajs), "hand": np.array(hand)}


def _resample(path: np.ndarray, n: int) -> np.ndarray:
    """(N, 2) polyline -> (n, 2) points evenly spaced by arc length."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, path[:, 0]), np.interp(u, s, path[:, 1])], axis=-1)


def demo_paths(seed: int = 0, n_paths: int = 3, horizon: int = 64) -> dict:
    """A path result for the viewer demo: shortest navigation-graph paths in a procedural indoor scene.

    The scene, graph and paths come from ``sdjax.data.indoor_scenes`` / ``sdjax.data.navgraph`` (the path task's
    dataset generator); each path is resampled to ``horizon`` points. Dataset paths, not model samples.
    """
    from sdjax.data import indoor_scenes, navgraph

    rng = np.random.default_rng(seed)
    sc = indoor_scenes.generate_scene(seed, n_points=32768)
    hmap = indoor_scenes.height_map(sc.points, sc.semantic)
    band = indoor_scenes.band_points(sc.points, hmap)
    cl = navgraph.clearance(band[:, :2], sc.bounds)
    G = navgraph.build_graph(cl, rng)
    paths = navgraph.generate_paths(G, rng)
    if not paths:
        raise RuntimeError(f"scene seed {seed} gave no paths; try another seed")
    pick = rng.choice(len(paths), size=min(n_paths, len(paths)), replace=False)
    xy = np.stack([_resample(np.asarray(paths[i][1], np.float64), horizon) for i in pick])
    return {"kind": np.array("path"), "path": xy, "scene_points": sc.points, "scene_colors": sc.colors,
            "scene_id": np.array([sc.name] * len(xy))}


def demo_arm(seed: int = 0, horizon: int = 64) -> dict:
    """An arm result for the viewer demo: RRT-Connect trajectories of the FK2Plan generator in a tabletop scene.

    From ``sdjax.data.fk2plan.generate_scene_trajectories`` (its ``tiny`` preset; OMPL, ~30 s on 2 cores); each
    trajectory is resampled to ``horizon`` frames. Dataset trajectories, not model samples.
    """
    from sdjax.data import fk2plan

    cfg = fk2plan.GenConfig.preset("tiny")
    out = fk2plan.generate_scene_trajectories(seed, dataclasses.replace(cfg, seed=seed))
    if not out["trajs"]:
        raise RuntimeError(f"fk2plan scene {seed} gave no trajectories")
    qs = []
    for _, tra in out["trajs"]:
        tra = np.asarray(tra, np.float64)
        u = np.linspace(0, len(tra) - 1, horizon)
        qs.append(np.stack([np.interp(u, np.arange(len(tra)), tra[:, j]) for j in range(7)], axis=-1))
    pts = np.asarray(out["pcd"])[:, :3]
    z = pts[:, 2]
    g = (90 + 120 * (z - z.min()) / max(float(np.ptp(z)), 1e-9)).astype(np.uint8)
    cols = np.stack([g, (0.8 * g).astype(np.uint8), (0.6 * g).astype(np.uint8)], axis=-1)
    return {"kind": np.array("arm"), "qpos": np.asarray(qs), "scene_points": pts, "scene_colors": cols,
            "scene_id": np.array([fk2plan.scene_id(seed)] * len(qs))}


def demo_pose(seed: int = 0, n_poses: int = 4) -> dict:
    """A pose result for the viewer demo: poses of the built-in body made by the pose generator in one
    procedural furnished room.

    From ``sdjax.data.human_scenes.generate_poses`` (2 candidates per support, 60 refinement steps; the pose task's
    dataset generator) in a ``sdjax.data.indoor_scenes`` room; up to ``n_poses`` kept poses, a sitting one first
    when there is one. Dataset poses, not model samples.
    """
    import jax
    import jax.numpy as jnp

    from sdjax.bodies.builtin import builtin_vertices, load_builtin_body
    from sdjax.data import human_scenes as hs
    from sdjax.data.indoor_scenes import generate_scene

    body = load_builtin_body()
    scene = generate_scene(np.random.default_rng([seed, 0]), name="room0000", n_points=32768, max_splits=1)
    out = hs.generate_poses(body, scene, seed, hs.PoseGenConfig(candidates=2, steps=60, n_points=2048))
    if not len(out["poses"]):
        raise RuntimeError(f"pose demo room {seed} gave no poses; try another seed")
    order = np.argsort([{"sit": 0, "lie": 1, "stand": 2}.get(str(k), 3) for k in out["kind"]], kind="stable")
    x = out["poses"][order[:n_poses]]
    v = np.asarray(jax.jit(jax.vmap(lambda p: builtin_vertices(body, p)[0]))(jnp.asarray(x)))
    return {"kind": np.array("pose"), "vertices": v, "faces": np.asarray(body.faces), "params": x,
            "scene_points": scene.points, "scene_colors": scene.colors,
            "scene_id": np.array([f"{scene.name} ({k})" for k in out["kind"][order[:n_poses]]])}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m sdjax.viz.screenshots", description=__doc__.splitlines()[0])
    p.add_argument("task", choices=["grasps", "arm", "path", "pose", "motion"])
    p.add_argument("--file", default=None, help="result .npz to show (default: the task's built-in demo)")
    p.add_argument("--out", default="docs/img", help="output folder")
    args = p.parse_args(argv)
    from sdjax.viz.browser import screenshot
    from sdjax.viz.viewer import view

    demos = {"grasps": demo_grasps, "path": demo_paths, "arm": demo_arm, "pose": demo_pose}
    if args.file is None and args.task not in demos:
        sys.exit(f"no built-in demo for {args.task!r}: pass --file")
    src = args.file if args.file is not None else demos[args.task]()
    v = view(src, fps=0)
    try:
        out = Path(args.out) / f"viewer_{args.task}.png"
        _, frac = screenshot(v.url, out, width=1280, height=800)
        print(f"wrote {out} ({frac:.1%} of the canvas drawn)")
    finally:
        v.stop()


if __name__ == "__main__":
    main()
