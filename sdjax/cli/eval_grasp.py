"""``sdjax-eval grasp``: physics-test a grasps file and print a Table-A1-like summary (success, diversity, penetration).

GRASPS_FILE is either

* an ``.npz`` with ``qpos`` (G, 33) [t (m), 6-D rotation, 24 MultiDex joints (rad)], ``object_name`` (G,) and
  optionally ``object_rot_mat`` (G, 3, 3) (the object rotated at the origin; grasps are re-expressed in the object
  frame before testing), e.g. an sdjax grasp dataset (``sdjax.data.grasp_dataset``); or
* SceneDiffuser's ``res_diffuser.pkl``: ``{'sample_qpos': {object_name: (k, 33)}}`` in the object frame.

Reading the file needs only NumPy (no model). Object names are library names (``sdjax.data.objects``), MultiDex
names (``ycb+baseball``, ``contactdb+cylinder_medium``; substitutes are found through their MultiDex name) or bare
names without the ``ycb+``/``contactdb+`` prefix when that is unambiguous. ``--object-mesh PATH`` tests every grasp
against one mesh instead (metres, or millimetres detected by size).

Outputs: a rich table (per object and overall) and a JSON file (``--out``, default next to GRASPS_FILE) with the
metrics of ``sdjax.tasks.grasp_metrics`` and the per-grasp verdicts.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from sdjax.sim._protocol import PRESETS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``sdjax-eval grasp`` arguments to ``parser``."""
    parser.add_argument("grasps_file", metavar="GRASPS_FILE",
                        help="npz with qpos (G,33) + object_name (G,) [+ object_rot_mat], or res_diffuser.pkl")
    parser.add_argument("--sim", choices=("mjx", "mujoco"), default="mujoco",
                        help="physics backend: mjx (jit + vmap on an accelerator) or mujoco (C MuJoCo process pool)")
    parser.add_argument("--protocol", type=_protocol_spec, default="scenediffuser", metavar="SPEC",
                        help=f"grasp-test protocol: a preset ({', '.join(sorted(PRESETS))}) or a variant with other "
                             "settings, PRESET:FIELD=VALUE[:...] such as scenediffuser:substeps=20 (fields of "
                             "sdjax.sim.GraspProtocol)")
    parser.add_argument("--mjx-impl", choices=("jax", "warp"), default="jax",
                        help="--sim mjx: MJX's JAX implementation, or MuJoCo Warp (needs warp-lang; collides like C "
                             "MuJoCo, see docs/performance.md)")
    parser.add_argument("--hand", default="shadowhand", help="hand model (sdjax.robots.load_hand name)")
    parser.add_argument("--workers", type=int, default=None, help="processes for --sim mujoco (default: all cores)")
    parser.add_argument("--out", default=None, help="JSON output (default: GRASPS_FILE.<protocol>_<sim>.json)")
    parser.add_argument("--object-mesh", default=None, help="test every grasp against this mesh file instead")
    parser.add_argument("--objects", default=None, help="comma-separated object names to keep (default: all)")
    parser.add_argument("--shared-programs", choices=("auto", "on", "off"), default="auto",
                        help="pad every object's collision hulls to a shared structure (pieces rounded up to 1/2/4/8/16, "
                             "64 vertices, grown <= 0.5 mm) so MJX compiles once per piece bucket and runs all objects "
                             "of a bucket in one batch; auto = on for --sim mjx with several objects")
    parser.add_argument("--joint-stats", default=None,
                        help="npz with mu (24,) and sigma (24,) training joint statistics, for k-sigma success")


def _read_npz(path: Path):
    from sdjax.data.grasp_dataset import make_grasp_dataset, to_object_frame

    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("qpos", "object_name") if k not in z.files]
        if missing:
            raise ValueError(f"{path}: expected keys qpos (G, 33) and object_name (G,), missing {missing} "
                             f"(file has {sorted(z.files)})")
        rot = z["object_rot_mat"] if "object_rot_mat" in z.files else None
        ds = make_grasp_dataset(z["qpos"], z["object_name"], rot)
    ds = to_object_frame(ds)
    return ds.qpos, np.asarray(ds.object_name).astype(str)


def _read_pkl(path: Path):
    with open(path, "rb") as f:
        data = pickle.load(f)  # noqa: S301 -- a results file the user asked to evaluate
    if not isinstance(data, dict) or not isinstance(data.get("sample_qpos"), dict):
        raise ValueError(f"{path}: expected SceneDiffuser's res_diffuser.pkl, a dict with 'sample_qpos': "
                         f"{{object_name: (k, 33)}}; got {type(data).__name__} with keys "
                         f"{sorted(data)[:10] if isinstance(data, dict) else '-'}")
    qs, names = [], []
    for name, q in data["sample_qpos"].items():
        q = np.asarray(q, np.float64)
        if q.ndim != 2 or q.shape[1] != 33:
            raise ValueError(f"{path}: sample_qpos[{name!r}]: expected (k, 33), got {q.shape}")
        qs.append(q)
        names += [str(name)] * len(q)
    if not qs:
        raise ValueError(f"{path}: sample_qpos is empty")
    return np.concatenate(qs), np.asarray(names)


def read_grasps_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a grasps file (npz or res_diffuser.pkl) into object-frame qpos (G, 33) and names (G,). NumPy only.

    Raises:
      FileNotFoundError: no such file.  ValueError: unknown format, missing keys, bad shapes, non-finite values.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"grasps file {path} not found")
    if path.suffix == ".npz":
        q, names = _read_npz(path)
    elif path.suffix in (".pkl", ".pickle"):
        q, names = _read_pkl(path)
    else:
        raise ValueError(f"{path}: expected a .npz grasps file or res_diffuser.pkl, got suffix {path.suffix!r}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{path}: qpos has {int(np.sum(~np.isfinite(q)))} non-finite values")
    return q, names


def resolve_object_name(name: str) -> str:
    """Library name of ``name``: itself, the object playing that MultiDex name, or the unique prefixed match.

    Raises:
      ValueError: unknown or ambiguous name (the message lists candidates).
    """
    from sdjax.data.objects import CATALOG

    if name in CATALOG:
        return name
    by_md = {s.multidex_name: s.name for s in CATALOG.values()}
    if name in by_md:
        return by_md[name]
    bare = name.split("+", 1)[-1]
    hits = sorted({s.name for s in CATALOG.values()
                   if s.multidex_name.split("+", 1)[-1] == bare or s.name.split("+", 1)[-1] == bare})
    if len(hits) == 1:
        return hits[0]
    if hits:
        raise ValueError(f"object name {name!r} is ambiguous: {hits}; give the prefixed name")
    raise ValueError(f"unknown object {name!r}; expected a library or MultiDex name such as 'ycb+baseball' "
                     f"(sdjax.data.objects.list_objects() gives all {len(CATALOG)})")


def _load_mesh_object(path: str):
    import trimesh

    from sdjax.data.objects import detect_scale
    from sdjax.data.sim_object import build_sim_object

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"--object-mesh {p} not found")
    mesh = trimesh.load_mesh(p)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"--object-mesh {p}: did not load as one triangle mesh")
    mesh.apply_scale(detect_scale(mesh))
    return build_sim_object(mesh, p.stem)


def _penetration(hand, qpos: np.ndarray, obj) -> np.ndarray:
    """(G,) m, max signed depth of the hand model's surface points inside ``obj`` (nearest-point rule)."""
    import jax
    import jax.numpy as jnp

    from sdjax.robots import build_kinematics, hand_points, qpos33_to_pose
    from sdjax.tasks.grasp_metrics import penetration_depth

    kin = build_kinematics(hand)
    pts = jax.jit(jax.vmap(lambda q: hand_points(kin, *qpos33_to_pose(q))[0]))(jnp.asarray(qpos, jnp.float32))
    return penetration_depth(np.asarray(pts), obj.points, obj.normals)


def _protocol_spec(text: str) -> str:
    """argparse type: a protocol preset or variant spec, checked by ``get_protocol`` (its error becomes the message)."""
    from sdjax.sim import get_protocol

    try:
        get_protocol(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def evaluate_file(args) -> dict:
    """Evaluate the grasps of ``args.grasps_file`` (see ``add_arguments``); returns the JSON record (unstamped)."""
    from sdjax.robots import load_hand
    from sdjax.sim import evaluate_grasps, get_protocol
    from sdjax.tasks.grasp_metrics import grasp_metrics

    qpos, names = read_grasps_file(args.grasps_file)
    if args.objects:
        keep = set(args.objects.split(","))
        mask = np.isin(names, list(keep))
        if not mask.any():
            raise ValueError(f"--objects {args.objects!r}: none of these names is in the file "
                             f"(file has {sorted(set(names))[:10]})")
        qpos, names = qpos[mask], names[mask]
    protocol = dataclasses.replace(get_protocol(args.protocol), mjx_impl=args.mjx_impl)
    hand = load_hand(args.hand)
    success = np.zeros(len(qpos), bool)
    pen = np.zeros(len(qpos))
    disp = np.zeros((len(qpos), 6))
    t0 = time.perf_counter()
    if args.object_mesh:
        groups = [(Path(args.object_mesh).stem, np.arange(len(qpos)), _load_mesh_object(args.object_mesh))]
        names = np.full(len(qpos), groups[0][0])
    else:
        from sdjax.data.objects import get_object

        groups = []
        for n in dict.fromkeys(names):
            groups.append((n, np.where(names == n)[0], get_object(resolve_object_name(n))))
    shared = args.shared_programs == "on" or (args.shared_programs == "auto" and args.sim == "mjx" and len(groups) > 1)
    if shared:
        from sdjax.sim import evaluate_grasps_multi

        oi = np.zeros(len(qpos), np.int64)
        for k, (_, idx, _) in enumerate(groups):
            oi[idx] = k
        print(f"  {len(groups)} objects, {len(qpos)} grasps, shared programs ({args.sim}, {protocol.name})", flush=True)
        v = evaluate_grasps_multi(hand, [g[2] for g in groups], qpos, oi, protocol=protocol, backend=args.sim,
                                  workers=args.workers)
        success, disp = v.success, v.displacement
    for label, idx, obj in groups:
        if not shared:
            print(f"  {label}: {len(idx)} grasps ({args.sim}, {protocol.name})", flush=True)
            v = evaluate_grasps(hand, obj, qpos[idx], protocol=protocol, backend=args.sim, workers=args.workers)
            success[idx] = v.success
            disp[idx] = v.displacement
        pen[idx] = _penetration(hand, qpos[idx], obj)
    seconds = time.perf_counter() - t0
    mu = sigma = None
    if args.joint_stats:
        with np.load(args.joint_stats, allow_pickle=False) as z:
            mu, sigma = z["mu"], z["sigma"]
    metrics = grasp_metrics(qpos[:, 9:], success, names, penetration=pen, mu=mu, sigma=sigma)
    return {"grasps_file": str(args.grasps_file), "sim": args.sim, "protocol": protocol.name, "hand": args.hand,
            "object_mesh": args.object_mesh, "seconds": seconds, "shared_programs": bool(shared), "metrics": metrics,
            "grasps": {"object_name": names.tolist(), "success": success.tolist(),
                       "penetration_m": pen.tolist(), "displacement_m": np.round(disp, 6).tolist()}}


def print_table(rec: dict) -> None:
    """Print a Table-A1-like summary of an ``evaluate_file`` record."""
    from rich.console import Console
    from rich.table import Table

    m = rec["metrics"]
    t = Table(title=f"grasp test: {rec['protocol']} protocol, {rec['sim']} backend, hand {rec['hand']}")
    for col in ("object", "n", "succ. (%)", "div. (rad)", "pen. (mm)"):
        t.add_column(col, justify="left" if col == "object" else "right")

    def row(name, r):
        f = lambda x, s=1.0, d=2: "-" if x is None or not np.isfinite(x) else f"{s * x:.{d}f}"  # noqa: E731
        t.add_row(name, str(r["n"]), f(r["success_rate"], 100.0), f(r["diversity_rad"], 1.0, 3),
                  f(r["penetration_mm"]))

    for name, r in m["per_object"].items():
        row(name, r)
    t.add_section()
    row("all", m)
    Console().print(t)
    if "ksigma" in m:
        print("k-sigma success: " + ", ".join(
            f"{k}σ {100 * v['rate']:.2f} % (n={v['n']})" if v["n"] else f"{k}σ - (n=0)" for k, v in m["ksigma"].items()))


def run(args) -> dict:
    """Entry point used by ``sdjax-eval grasp``: evaluate, print the table, write the JSON."""
    from sdjax import results

    try:
        rec = results.stamp(evaluate_file(args))
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"sdjax-eval grasp: {e}")
    out = Path(args.out) if args.out else Path(str(args.grasps_file) + f".{rec['protocol']}_{rec['sim']}.json")
    results.write_json(out, rec)
    print_table(rec)
    print(f"wrote {out}")
    return rec
