"""Does MJX find the hand-object contacts C MuJoCo finds? One collision pass over dataset grasps, both engines.

For each object, the first ``--per-object`` grasps of the dataset (``assets/grasps_small`` by default) are placed
in the grasp-test scene at their initial pose (no dynamics) and collided by C MuJoCo (``mj_forward``) and by MJX
(``mjx.collision``, float32). A hand-geom / object-piece pair *touches* in an engine when its deepest contact there
has a negative distance. Recorded per object and scene variant (``padded``: the hulls of ``evaluate_grasps_multi``,
64 vertices, triangulated for MJX; ``raw``: the object's own hulls, MJX's own face merging): the pairs touching in C
MuJoCo, how many of them MJX misses (no contact at all), their depths, and the depth agreement where both touch.

A missed pair is a finger or palm segment that C MuJoCo pushes out of the object while MJX lets it pass through; a
grasp that depends on it holds in C MuJoCo and slips in MJX.

  python evals/mjx_contact_coverage.py --objects contactdb+cylinder_small,ycb+tuna_fish_can --per-object 32

Writes ``--out`` (default docs/results/mjx_contact_coverage.json): a list of runs {machine, object, variant, grasps,
pairs_touching_c, pairs_missed_mjx, missed_fraction, missed_depth_mm_median, missed_depth_mm_max,
both_abs_diff_mm_median, both_abs_diff_mm_max, pairs_touching_mjx_only, touching_by_kind, missed_by_kind (by
the hand geom's type), command, date}, merged by (machine, object, variant, grasps).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "results" / "mjx_contact_coverage.json"
VARIANTS = ("padded", "raw", "padded+fallback")


def deepest_per_pair(dist: np.ndarray, geom: np.ndarray) -> dict[tuple[int, int], float]:
    """{(geom1, geom2): min distance} over contacts ``dist`` (n,) of geom pairs ``geom`` (n, 2)."""
    out: dict[tuple[int, int], float] = {}
    for dv, (g1, g2) in zip(np.asarray(dist, float), np.asarray(geom, int)):
        k = (int(g1), int(g2))
        out[k] = min(out.get(k, np.inf), float(dv))
    return out


def compare(c_pairs: list[dict], m_pairs: list[dict], kind=lambda pair: "all") -> dict:
    """Coverage statistics of MJX's per-pair contacts against C MuJoCo's, over grasps (lists of per-pair dicts);
    ``kind(pair)`` names a pair's class for the ``missed_by_kind`` / ``touching_by_kind`` counts."""
    missed, both, extra, n_c = [], [], 0, 0
    by_kind: dict[str, list[int]] = {}
    for cp, mp in zip(c_pairs, m_pairs):
        for k, dc in cp.items():
            if dc >= 0:
                continue
            n_c += 1
            dm = mp.get(k, np.inf)
            (both.append(abs(dc - dm)) if dm < 0 else missed.append(dc))
            c = by_kind.setdefault(kind(k), [0, 0])
            c[0] += 1
            c[1] += int(dm >= 0)
        extra += sum(1 for k, dm in mp.items() if dm < 0 and cp.get(k, np.inf) >= 0)
    missed_mm = -1e3 * np.asarray(missed)
    return dict(pairs_touching_c=n_c, pairs_missed_mjx=len(missed), missed_fraction=len(missed) / max(n_c, 1),
                missed_depth_mm_median=float(np.median(missed_mm)) if len(missed) else 0.0,
                missed_depth_mm_max=float(missed_mm.max()) if len(missed) else 0.0,
                both_abs_diff_mm_median=float(1e3 * np.median(both)) if both else None,
                both_abs_diff_mm_max=float(1e3 * np.max(both)) if both else None,
                pairs_touching_mjx_only=extra, touching_by_kind={k: v[0] for k, v in sorted(by_kind.items())},
                missed_by_kind={k: v[1] for k, v in sorted(by_kind.items())})


def main(argv=None) -> int:
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

    from sdjax import results
    from sdjax.data.objects import get_object
    from sdjax.robots import load_hand
    from sdjax.sim import build_grasp_scene, get_protocol
    from sdjax.sim import _mujoco_backend as mb
    from sdjax.sim._evaluate import rows_to_sim, shared_padding
    from sdjax.sim._mjx_backend import _device_model
    from sdjax.sim._mjx_capsule import capsule_fallback

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="contactdb+cylinder_small,ycb+tuna_fish_can,ycb+rubiks_cube",
                   help="comma-separated library objects with grasps in the dataset")
    p.add_argument("--per-object", type=int, default=32, help="grasps per object (its first ones in the dataset)")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma list of {VARIANTS}")
    p.add_argument("--data-dir", default=str(ROOT / "assets" / "grasps_small"), help="dataset with grasps.npz")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="results JSON (merged)")
    a = p.parse_args(argv)
    hand, pr = load_hand("shadowhand"), get_protocol("scenediffuser")
    data = np.load(Path(a.data_dir) / "grasps.npz", allow_pickle=True)
    rows = []
    for name in a.objects.split(","):
        sel = np.where(data["object_name"] == name)[0][: a.per_object]
        if not len(sel):
            raise SystemExit(f"--objects: {name!r} has no grasps in {a.data_dir}")
        obj = get_object(name)
        for variant in a.variants.split(","):
            if variant not in VARIANTS:
                raise SystemExit(f"--variants: unknown {variant!r}; expected some of {VARIANTS}")
            padded = variant.startswith("padded")
            sc = build_grasp_scene(hand, obj, pr, padding=shared_padding(obj) if padded else None)
            q30 = rows_to_sim({0: sc}, data["qpos"][sel], np.zeros(len(sel), int))
            qpos, c_pairs = [], []
            for q in q30:
                d = mb.initial_state(sc, q)
                mujoco.mj_forward(sc.model, d)
                qpos.append(d.qpos.copy())
                c_pairs.append(deepest_per_pair([c.dist for c in d.contact[: d.ncon]],
                                                [(c.geom1, c.geom2) for c in d.contact[: d.ncon]]))
            mx = _device_model(sc, jax.devices()[0])
            collide = jax.jit(jax.vmap(lambda qp, mx=mx: mjx.collision(
                mx, mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qp)))._impl.contact))
            with capsule_fallback() if variant.endswith("+fallback") else contextlib.nullcontext():
                con = collide(jnp.asarray(np.array(qpos), jnp.float32))  # traced here, inside the context
            dist, geom = np.asarray(con.dist), np.asarray(con.geom)
            m_pairs = [deepest_per_pair(dist[b], geom[b]) for b in range(len(q30))]
            kind = lambda k, m=sc.model: mujoco.mjtGeom(int(m.geom_type[k[0]])).name[7:].lower()  # noqa: E731
            row = dict(object=name, variant=variant, grasps=len(sel), pieces=len(obj.hulls),
                       **compare(c_pairs, m_pairs, kind))
            rows.append(results.stamp(row))
            print(f"{name} {variant}: MJX misses {row['pairs_missed_mjx']} of {row['pairs_touching_c']} touching pairs "
                  f"(median depth {row['missed_depth_mm_median']:.2f} mm, max {row['missed_depth_mm_max']:.2f} mm); "
                  f"where both touch, depths differ by {row['both_abs_diff_mm_median']} mm (median)", flush=True)
    results.append_runs(a.out, rows, key=("machine", "object", "variant", "grasps"))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
