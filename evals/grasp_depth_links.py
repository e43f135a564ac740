"""Where a grasp's deepest point sits: on a link the penetration guidance can move, or on one it cannot.

The results' penetration (SceneDiffuser's metric) is a grasp's max nearest-point depth over all hand surface points
(``sdjax.tasks.grasp_metrics.penetration_depth``). The guidance keeps the original's mask: it never moves the
translation or the two wrist joints, so the forearm, wrist and palm links stay where the sampler put them and only the
finger links can leave the object. This script splits each grasp's max depth by link: for grasps files written by
``sdjax-sample`` / ``sdjax-eval --save-grasps`` (object-frame qpos), it reports per file and per object the mean max
depth, the share of grasps whose deepest point lies on a link the guidance cannot move, and the mean max depth over
the movable (finger) links and over the fixed ones. Which links are fixed is derived, not listed: a link is fixed when
moving every guided joint leaves its pose unchanged.

It also checks the nearest-point rule against the object's SDF (``sdf_penetration_depth``): the mean max depth by
each, the share of grasps whose nearest-point depth exceeds the SDF's by more than 5 mm, and the hand points the
nearest-point rule puts more than 5 mm inside while the SDF puts them more than 5 mm outside ("false inside"), with
the share of those that any convex piece of the physics test's decomposition contains (an independent check of which
of the two is wrong: the pieces are the geometry the simulator collides with).

    python evals/grasp_depth_links.py raw_0=/tmp/raw_0.npz raw_0.1=/tmp/raw_0.1.npz \\
        --out docs/results/grasp_depth_links.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def fixed_links(kin) -> np.ndarray:
    """(L,) bool: links whose pose does not change when every guided joint (``GUIDED_DIMS``) moves by 0.3 rad."""
    import jax.numpy as jnp

    from sdjax.robots import fk
    from sdjax.tasks.grasp import GUIDED_DIMS

    guided = np.asarray(GUIDED_DIMS[3:], bool)  # (24,) joints of x = [t 3, q 24]
    q0 = 0.5 * (np.asarray(kin.lower) + np.asarray(kin.upper))
    q1 = np.where(guided, q0 + 0.3, q0)
    t, R = jnp.zeros(3), jnp.eye(3)
    p0, r0 = fk(kin, t, R, jnp.asarray(q0, jnp.float32))
    p1, r1 = fk(kin, t, R, jnp.asarray(q1, jnp.float32))
    moved = (np.abs(np.asarray(p1 - p0)).max(axis=1) > 1e-6) | (np.abs(np.asarray(r1 - r0)).max(axis=(1, 2)) > 1e-6)
    return ~moved


def hand_surface_points(kin, qpos: np.ndarray) -> np.ndarray:
    """(G, P, 3) hand surface points (m, object frame) of object-frame grasps (G, 33)."""
    import jax.numpy as jnp

    from experiments.grasp_multidex import _surface_points

    return np.asarray(_surface_points(kin, jnp.asarray(qpos, jnp.float32)), np.float64)


def point_depths(hp: np.ndarray, object_name: np.ndarray) -> np.ndarray:
    """(G, P) signed nearest-point depth (m) of every hand surface point ``hp`` (G, P, 3), as in
    ``penetration_depth``, against each grasp's object."""
    from sdjax.data import objects
    from sdjax.tasks.grasp_metrics import nearest_point_depths

    out = np.zeros(hp.shape[:2])
    for n in sorted(set(object_name.tolist())):
        sel = np.nonzero(object_name == n)[0]
        out[sel] = nearest_point_depths(hp[sel], *objects.get_surface(n))
    return out


def in_any_hull(points: np.ndarray, hulls) -> np.ndarray:
    """(N,) bool: the points some convex piece ((verts, faces) pairs) contains."""
    from scipy.spatial import Delaunay

    pts = np.asarray(points, np.float64)
    out = np.zeros(len(pts), bool)
    for v, _ in hulls:
        out |= Delaunay(np.asarray(v, np.float64)).find_simplex(pts) >= 0
    return out


def sdf_check(hp: np.ndarray, object_name: np.ndarray, depth: np.ndarray, margin: float = 0.005) -> dict:
    """Nearest-point depths ``depth`` (G, P) of the hand points ``hp`` (G, P, 3) against the SDF's, per grasp and
    over points (module docstring)."""
    from sdjax.data import objects
    from sdjax.tasks.grasp_metrics import sdf_point_depths

    sdf = np.zeros_like(depth)
    false_in = contained = 0
    for n in sorted(set(object_name.tolist())):
        sel = np.nonzero(object_name == n)[0]
        o = objects.get_object(n)
        sdf[sel] = sdf_point_depths(hp[sel], o.sdf)
        f = (depth[sel] > margin) & (sdf[sel] < -margin)
        false_in += int(f.sum())
        contained += int(in_any_hull(hp[sel][f], o.hulls).sum()) if f.any() else 0
    return {"max_sdf": sdf.max(axis=1), "overstated": depth.max(axis=1) - sdf.max(axis=1) > margin,
            "false_inside_points": false_in, "false_inside_in_a_hull": contained}


def depth_split(depth: np.ndarray, point_link: np.ndarray, fixed: np.ndarray) -> dict[str, np.ndarray]:
    """Per grasp (G,): ``max`` depth (m), ``max_fixed`` / ``max_moved`` over the points of fixed / movable links,
    ``on_fixed`` whether the deepest point is on a fixed link, ``link`` the deepest point's link index."""
    on_fixed_pt = fixed[point_link]  # (P,)
    arg = np.argmax(depth, axis=1)
    return {"max": depth.max(axis=1), "max_fixed": depth[:, on_fixed_pt].max(axis=1),
            "max_moved": depth[:, ~on_fixed_pt].max(axis=1), "on_fixed": on_fixed_pt[arg],
            "link": np.asarray(point_link)[arg]}


def summarize(split: dict[str, np.ndarray], names: np.ndarray, link_names) -> dict:
    """Means (mm) and shares over all grasps and per object; the links that hold the max depth most often."""
    def block(sel):
        d = {"grasps": int(sel.sum()), "mean_max_depth_mm": float(1000 * split["max"][sel].mean()),
             "mean_max_depth_fixed_links_mm": float(1000 * split["max_fixed"][sel].mean()),
             "mean_max_depth_finger_links_mm": float(1000 * split["max_moved"][sel].mean()),
             "share_deepest_on_fixed_link": float(split["on_fixed"][sel].mean())}
        inside = split["max"][sel] > 0
        d["share_deepest_on_fixed_link_when_inside"] = (float(split["on_fixed"][sel][inside].mean())
                                                         if inside.any() else float("nan"))
        return d

    out = block(np.ones(len(names), bool))
    links, counts = np.unique(split["link"], return_counts=True)
    order = np.argsort(-counts)[:5]
    out["deepest_links"] = {str(link_names[links[i]]): int(counts[i]) for i in order}
    out["per_object"] = {n: block(names == n) for n in sorted(set(names.tolist()))}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("files", nargs="+", metavar="LABEL=PATH",
                   help="grasps files (sdjax-sample / sdjax-eval --save-grasps output, object-frame qpos) with a label")
    p.add_argument("--hand", default="shadowhand", help="hand model (sdjax.robots.load_hand)")
    p.add_argument("--out", default=str(ROOT / "docs/results/grasp_depth_links.json"), help="results JSON")
    args = p.parse_args(argv)

    from sdjax.results import command_line, machine_name, today, write_json
    from sdjax.robots import build_kinematics, load_hand

    kin = build_kinematics(load_hand(args.hand))
    fixed = fixed_links(kin)
    point_link = np.asarray(kin.point_link)
    rec = {"fixed_links": [n for n, f in zip(kin.link_names, fixed) if f],
           "finger_links": [n for n, f in zip(kin.link_names, fixed) if not f], "files": {}}
    for spec in args.files:
        label, sep, path = spec.partition("=")
        if not sep or not path:
            p.error(f"expected LABEL=PATH, got {spec!r}")
        if not Path(path).is_file():
            p.error(f"{path}: no such grasps file (write one with sdjax-sample --out PATH)")
        g = np.load(path, allow_pickle=False)
        if "qpos" not in g.files or "object_name" not in g.files:
            p.error(f"{path}: expected a grasps file with qpos and object_name, got {sorted(g.files)}")
        names = np.asarray(g["object_name"]).astype(str)
        hp = hand_surface_points(kin, np.asarray(g["qpos"]))
        depth = point_depths(hp, names)
        split = depth_split(depth, point_link, fixed)
        s = summarize(split, names, kin.link_names)
        chk = sdf_check(hp, names, depth)
        s.update(mean_max_depth_sdf_mm=float(1000 * chk["max_sdf"].mean()),
                 share_overstated_by_5mm=float(chk["overstated"].mean()),
                 false_inside_points=chk["false_inside_points"],
                 false_inside_points_in_a_hull=chk["false_inside_in_a_hull"])
        for n, v in s["per_object"].items():
            m = names == n
            v.update(mean_max_depth_sdf_mm=float(1000 * chk["max_sdf"][m].mean()),
                     share_overstated_by_5mm=float(chk["overstated"][m].mean()))
        s.update(path=path, guidance_scale=float(g["guidance_scale"]) if "guidance_scale" in g.files else None)
        rec["files"][label] = s
        print(f"{label}: max depth {s['mean_max_depth_mm']:.2f} mm, fixed links "
              f"{s['mean_max_depth_fixed_links_mm']:.2f} mm, finger links {s['mean_max_depth_finger_links_mm']:.2f} "
              f"mm, deepest on a fixed link {100 * s['share_deepest_on_fixed_link']:.1f} % of {s['grasps']}; by the "
              f"SDF {s['mean_max_depth_sdf_mm']:.2f}"
              f" mm ({100 * s['share_overstated_by_5mm']:.1f} % overstated by > 5 mm; {s['false_inside_points']} false"
              f" inside points, {s['false_inside_points_in_a_hull']} of them in a convex piece)")
    rec.update(machine=machine_name(), command=command_line(), date=today())
    write_json(args.out, rec)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
