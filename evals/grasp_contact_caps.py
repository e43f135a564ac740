"""MJX contact caps: how much a grasp test speeds up when MJX works on fewer contacts, and what it does to verdicts.

MJX (JAX implementation) has no dynamic broad phase: every hand-piece pair of the scene runs the narrow phase every
step, and every pair's contacts (2 per capsule pair, 4 per box pair) become constraint rows whether they touch or not.
A padded object of 16 pieces thus carries 16 x 46 = 736 contacts (2944 pyramidal rows) where a grasp touches a few
dozen. The protocol fields ``mjx_max_geom_pairs`` (G) and ``mjx_max_contacts`` (K) set MJX's own ``max_geom_pairs`` /
``max_contact_points`` numerics (``sdjax.sim._protocol``): G keeps, per collision group (one object piece x one hand
geom type), the G pairs with the nearest bounding spheres; K keeps the K deepest contacts. A ``:fb`` suffix
(``G:K:fb``) also compiles with ``sdjax.sim._mjx_capsule``'s capsule routine (``mjx_capsule_fallback``), which adds
the contacts MJX's own routine misses.

For each object, the grasp set is its first grasps in the shipped small dataset (``assets/grasps_small``),
perturbed at levels 0, 0.5, 1, 2 x (1 cm, 0.25 rad) as in ``bench_grasp_eval.py`` so that some pass and some fail.
Every object is padded as in ``evaluate_grasps_multi`` (the path ``sdjax-eval --exp grasp_multidex`` takes). Each cap
setting ``G:K`` (``-1`` = no cap; the first setting is the uncapped reference) runs the whole protocol in MJX; C
MuJoCo (which ignores the caps) gives the reference verdicts. Recorded per object and setting: MJX run time per
grasp test (compilation apart), the static contact count, success, and verdict agreement with C MuJoCo and with
uncapped MJX. float32 MJX is chaotic on borderline grasps (any change of summation order can flip one), so the
measure of a cap is its agreement with C MuJoCo beside uncapped MJX's own.

  python evals/grasp_contact_caps.py --objects contactdb+cylinder_small,ycb+rubiks_cube --per-object 16 \\
      --caps=-1:-1,-1:64,6:48

Writes ``--out`` (default docs/results/grasp_contact_caps.json): {runs: [{machine, object, pieces, grasps,
max_geom_pairs, max_contacts, capsule_fallback, mjx_impl, ncon, mjx_ms_per_test, compile_s, success, agree_mujoco,
agree_uncapped, command,
date}], mujoco: {"object/grasps": {success, grasps, seconds, machine}}}; rows are merged by (machine, object,
grasps, G, K, fallback).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "results" / "grasp_contact_caps.json"
DEFAULT_OBJECTS = "contactdb+cylinder_small,ycb+tuna_fish_can,ycb+rubiks_cube"


def parse_caps(text: str) -> list[tuple[int, int, bool, str]]:
    """``"G:K,G:K:fb,G:K:warp"`` -> [(G, K, fallback, mjx_impl)]; each number a positive integer or -1 (no cap); a
    ``:fb`` suffix also switches on ``GraspProtocol.mjx_capsule_fallback``, ``:warp`` runs MuJoCo Warp
    (``GraspProtocol.mjx_impl = "warp"``; its broad phase makes the caps moot, so use it with -1:-1)."""
    out = []
    for item in text.split(","):
        parts = item.split(":")
        suffix = parts[2] if len(parts) == 3 else ""
        try:
            if len(parts) not in (2, 3) or suffix not in ("", "fb", "warp"):
                raise ValueError
            g, k = (int(x) for x in parts[:2])
        except ValueError:
            raise SystemExit(f"--caps: expected G:K, G:K:fb or G:K:warp items such as -1:-1,-1:64,-1:-1:fb,"
                             f"-1:-1:warp, got {item!r}") from None
        if (g < 1 and g != -1) or (k < 1 and k != -1):
            raise SystemExit(f"--caps: each of G, K must be >= 1 or -1 (no cap), got {item!r}")
        out.append((g, k, suffix == "fb", "warp" if suffix == "warp" else "jax"))
    return out


def grasp_set_of(name: str, n: int, seed: int, data_dir: Path) -> np.ndarray:
    """(n, 33) perturbed copies of the first ceil(n / 4) grasps of ``name`` in the dataset at ``data_dir``."""
    from sdjax.sim._handmade import perturb_grasps

    d = np.load(data_dir / "grasps.npz", allow_pickle=True)
    rows = np.where(d["object_name"] == name)[0]
    if not len(rows):
        have = sorted(set(d["object_name"].tolist()))
        raise SystemExit(f"--objects: {name!r} has no grasps in {data_dir}; it has {have}")
    base = d["qpos"][rows[: max(1, -(-n // 4))]]
    return perturb_grasps(base, n, seed)


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def main(argv=None) -> int:
    from mujoco.mjx._src.collision_driver import make_condim

    from sdjax import results
    from sdjax.data.objects import get_object
    from sdjax.robots import load_hand
    from sdjax.sim import build_grasp_scene, get_protocol
    from sdjax.sim._evaluate import evaluate_grasps_multi, shared_padding

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default=DEFAULT_OBJECTS, help="comma-separated library objects of the dataset")
    p.add_argument("--per-object", type=int, default=16, help="grasps per object (a multiple of 4: 4 noise levels)")
    p.add_argument("--caps", default="-1:-1,-1:64,6:48",
                   help="comma-separated max_geom_pairs:max_contacts settings (-1 = no cap), each with an optional "
                        ":fb (the capsule fallback too); the first is the reference MJX run (pass it as --caps=... "
                        "when it starts with -1)")
    p.add_argument("--protocol", default="scenediffuser", help="grasp-test preset")
    p.add_argument("--data-dir", default=str(ROOT / "assets" / "grasps_small"), help="dataset with grasps.npz")
    p.add_argument("--seed", type=int, default=0, help="perturbation seed")
    p.add_argument("--workers", type=int, default=2, help="C MuJoCo processes")
    p.add_argument("--no-mujoco", action="store_true", help="skip the C MuJoCo reference verdicts")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="results JSON (merged)")
    a = p.parse_args(argv)
    caps = parse_caps(a.caps)
    if a.per_object < 4:
        raise SystemExit(f"--per-object: expected >= 4, got {a.per_object}")
    base = get_protocol(a.protocol)
    hand = load_hand("shadowhand")
    rows, ref = [], {}
    for name in a.objects.split(","):
        obj = get_object(name)
        q = grasp_set_of(name, a.per_object, a.seed, Path(a.data_dir))
        idx = np.zeros(len(q), np.int64)
        mj = None
        if not a.no_mujoco:
            t0 = time.perf_counter()
            mj = evaluate_grasps_multi(hand, [obj], q, idx, protocol=base, backend="mujoco", workers=a.workers)
            ref[f"{name}/{len(q)}"] = dict(success=float(mj.success.mean()), grasps=len(q),
                                           seconds=time.perf_counter() - t0, machine=results.machine_name())
            log(f"{name}: C MuJoCo success {mj.success.mean():.3f} ({time.perf_counter() - t0:.0f} s)")
        first = None
        for g, k, fb, impl in caps:
            pr = dataclasses.replace(base, mjx_max_geom_pairs=g, mjx_max_contacts=k, mjx_capsule_fallback=fb,
                                     mjx_impl=impl)
            sc = build_grasp_scene(hand, obj, pr, padding=shared_padding(obj))
            t = {}
            v = evaluate_grasps_multi(hand, [obj], q, idx, protocol=pr, backend="mjx", timings=t)
            first = v if first is None else first
            row = dict(object=name, pieces=len(obj.hulls), padded_pieces=sc.padding.n_pieces, grasps=len(q),
                       protocol=pr.name, max_geom_pairs=g, max_contacts=k, capsule_fallback=fb, mjx_impl=impl,
                       ncon=int(len(make_condim(sc.model))),
                       mjx_ms_per_test=1e3 * t["run_s"] / len(q), compile_s=t["compile_s"],
                       success=float(v.success.mean()),
                       agree_mujoco=None if mj is None else float(np.mean(v.success == mj.success)),
                       agree_uncapped=float(np.mean(v.success == first.success)))
            rows.append(results.stamp(row))
            save(a.out, rows, ref)  # after every setting, so a run cut short keeps what it measured
            log(f"{name} G={g} K={k}{' +fallback' if fb else ''}{' warp' if impl == 'warp' else ''}: ncon {row['ncon']}, "
                f"{row['mjx_ms_per_test']:.0f} ms/test, success "
                f"{row['success']:.3f}, agree C {row['agree_mujoco']}, agree uncapped {row['agree_uncapped']:.3f}")
    print(f"wrote {a.out}")
    return 0


def save(path, rows: list[dict], ref: dict) -> None:
    """Merge ``rows`` (by machine, object, grasps, G, K, fallback, MJX implementation) and the C MuJoCo references
    into ``path``."""
    from sdjax import results

    old = results.read_json(path, default={}) or {}
    key = ("machine", "object", "grasps", "max_geom_pairs", "max_contacts", "capsule_fallback", "mjx_impl")
    k_of = lambda r: tuple(r.get(k, "jax" if k == "mjx_impl" else False) for k in key)  # noqa: E731
    new = {k_of(r) for r in rows}
    keep = [r for r in old.get("runs", []) if k_of(r) not in new]
    results.write_json(path, {"runs": keep + rows, "mujoco": {**old.get("mujoco", {}), **ref}})


if __name__ == "__main__":
    sys.exit(main())
