"""Which synthesizer settings raise the physics pass rate on hard (large) objects? Run variants and compare.

Every variant runs the ``multidex_like`` pipeline (C MuJoCo filter, protocol ``scenediffuser``) on the same objects
with the same number of candidates each, from the same seed, and differs from the preset only in the settings it
names. The default objects are six large YCB objects, where the preset's pass rate is lowest, plus two small
controls (banana, cube_medium).

    python evals/synth_probe.py                                  # the variants below, 48 candidates per object
    python evals/synth_probe.py --variants preset,steps_1000 --n 32

Variants (``--variants``, comma-separated names of ``VARIANTS``):

* ``preset``: the preset's settings (bounding-sphere palm distance, uniform roll, unit contact forces, 300 steps).
* ``support``: the palm's initial distance measured from the object's supporting plane in the approach direction.
* ``aligned``: ``support`` + the hand rolled so the fingers curl along the object's thinnest extent (jitter 0.3 rad).
* ``aligned_thumb4``: ``aligned`` + the thumb contact's force 4 in the force-closure term (balances 4 fingers).
* ``steps_1000``: the preset with 1000 optimisation steps instead of 300.
* ``support_open_0.2``, ``support_open_0.35``, ``support_open_0.65``, ``support_open_0.8``: ``support`` with the
  fingers starting more open or more closed (the preset starts them at half their range).
* ``close``: the preset + 80 iterations of kinematic finger closing (``SynthConfig.close_steps``, 0.02 rad each).
* ``support_close``: ``support`` + the same closing.  ``close_steps_1000``: ``steps_1000`` + the same closing.
* ``collision_close``, ``support_collision_close``: ``close``, ``support_close`` with the energy's hand points and
  contact candidates sampled from the collision geoms (``PipelineConfig.surface_source``), which the physics test
  touches with.
* ``support_collision_close_open_0.35``, ``support_collision_close_open_0.2``: ``support_collision_close`` with the
  fingers starting more open (0.35, 0.2).
* ``support_collision_close_pen300``: ``support_collision_close`` with penetration weight 300 instead of 100.
* ``preset_pen_sphere100``, ``preset_pen_sphere300``, ``preset_pen_sphere1000``: the preset with the hand's sphere
  proxies also tested against the object's SDF (``EnergyWeights.w_pen_sphere`` 100 / 300 / 1000; the preset's
  object-into-hand term tests them only against the object's 256 surface samples, which leave gaps on large
  objects).

Writes ``docs/results/synth_probe.json`` (``--out``; variants already in the file are kept unless run again, when
the objects and candidate count match): per variant and object, validated grasps, candidates, pass
rate, plus the mean penetration and diversity of the validated grasps, the median initial penetration of all
candidates in the physics test (C MuJoCo's deepest hand-object contact, mm) and the synthesis / physics seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

import numpy as np

from sdjax.results import RESULTS_DIR, command_line, machine_name, read_json, today, write_json

OBJECTS = ("ycb+cracker_box", "ycb+bleach_cleanser", "ycb+mustard_bottle", "ycb+sugar_box", "ycb+master_chef_can",
           "ycb+power_drill", "contactdb+banana", "contactdb+cube_medium")

VARIANTS = {
    "preset": {},
    "support": {"synth": {"init_distance": "support"}},
    "aligned": {"synth": {"init_distance": "support", "init_roll": "aligned", "roll_jitter": 0.3}},
    "aligned_thumb4": {"synth": {"init_distance": "support", "init_roll": "aligned", "roll_jitter": 0.3},
                       "weights": {"fc_first_force": 4.0}},
    "steps_1000": {"synth": {"num_steps": 1000}},
    "support_open_0.2": {"synth": {"init_distance": "support", "joint_open": 0.2}},
    "support_open_0.35": {"synth": {"init_distance": "support", "joint_open": 0.35}},
    "support_open_0.65": {"synth": {"init_distance": "support", "joint_open": 0.65}},
    "support_open_0.8": {"synth": {"init_distance": "support", "joint_open": 0.8}},
    "close": {"synth": {"close_steps": 80}},
    "support_close": {"synth": {"init_distance": "support", "close_steps": 80}},
    "close_steps_1000": {"synth": {"num_steps": 1000, "close_steps": 80}},
    "collision_close": {"pipeline": {"surface_source": "collision"}, "synth": {"close_steps": 80}},
    "support_collision_close": {"pipeline": {"surface_source": "collision"},
                                "synth": {"init_distance": "support", "close_steps": 80}},
    "support_collision_close_open_0.35": {"pipeline": {"surface_source": "collision"},
                                          "synth": {"init_distance": "support", "close_steps": 80, "joint_open": 0.35}},
    "support_collision_close_open_0.2": {"pipeline": {"surface_source": "collision"},
                                         "synth": {"init_distance": "support", "close_steps": 80, "joint_open": 0.2}},
    "preset_pen_sphere100": {"weights": {"w_pen_sphere": 100.0}},
    "preset_pen_sphere300": {"weights": {"w_pen_sphere": 300.0}},
    "preset_pen_sphere1000": {"weights": {"w_pen_sphere": 1000.0}},
    "support_collision_close_pen300": {"pipeline": {"surface_source": "collision"},
                                       "synth": {"init_distance": "support", "close_steps": 80},
                                       "weights": {"w_pen": 300.0}},
}


def variant_config(name: str, objects, n: int, workers: int | None):
    """The ``multidex_like`` preset on ``objects``, ``n`` candidates each (one round), C MuJoCo, with the variant's
    synthesizer and energy settings."""
    from sdjax.synth import PRESETS

    if name not in VARIANTS:
        raise SystemExit(f"synth_probe: unknown variant {name!r}; choose from {', '.join(VARIANTS)}")
    cfg = PRESETS["multidex_like"]
    v = VARIANTS[name]
    return cfg.replace(objects=tuple(objects), batch=n, max_candidates=n, per_object=10 * n, sim_backend="mujoco",
                       allocation="fixed", workers=workers, **v.get("pipeline", {}),
                       synth=dataclasses.replace(cfg.synth, **v.get("synth", {})),
                       weights=dataclasses.replace(cfg.weights, **v.get("weights", {})))


def main(argv=None) -> int:
    from sdjax.cli.synth import run
    from sdjax.synth import load_shard, shard_path

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--variants", default="preset,support,aligned,aligned_thumb4,steps_1000",
                   help=f"comma-separated variants, of: {', '.join(VARIANTS)}")
    p.add_argument("--objects", nargs="*", default=list(OBJECTS), help="library object names")
    p.add_argument("--n", type=int, default=48, help="candidates per object and variant")
    p.add_argument("--workers", type=int, default=None, help="C MuJoCo processes (default: all cores)")
    p.add_argument("--out", default=str(RESULTS_DIR / "synth_probe.json"), help="results JSON")
    args = p.parse_args(argv)
    names = [v for v in args.variants.split(",") if v]
    cfgs = {v: variant_config(v, args.objects, args.n, args.workers) for v in names}  # fail early on bad names
    rows = []
    for v in names:
        with tempfile.TemporaryDirectory() as d:
            st = run(cfgs[v], d, progress=False)
            pen = {o: np.asarray(load_shard(shard_path(d, o)).init_penetration) for o in args.objects}
        row = {"variant": v, "settings": VARIANTS[v], "command": command_line(), "date": today(),
               "candidate_pass_rate": st["candidate_pass_rate"],
               "validated": st["grasps_total"], "penetration_mm": st["penetration_mm"],
               "diversity_rad": st["diversity_rad"], "synth_s": st["synth_s"], "sim_s": st["sim_s"],
               "candidate_init_penetration_mm_median": float(np.median(np.concatenate(list(pen.values()))) * 1e3),
               "per_object": {o: {"validated": st["grasps_per_object"].get(o, 0),
                                  "candidates": st["candidates_per_object"][o],
                                  "init_penetration_mm_median": float(np.median(pen[o]) * 1e3)}
                              for o in args.objects}}
        rows.append(row)
        counts = ", ".join(f"{o.split('+')[-1]} {c['validated']}/{c['candidates']}"
                           for o, c in row["per_object"].items())
        print(f"synth_probe: {v}: pass rate {row['candidate_pass_rate']:.3f}, {counts}", flush=True)
    old = read_json(args.out, {})
    if old.get("objects") == list(args.objects) and old.get("candidates_per_object") == args.n:
        kept = [r for r in old["variants"] if r["variant"] not in names]
        rows = [{"command": old.get("command"), "date": old.get("date"), **r} for r in kept] + rows
    write_json(args.out, {"objects": list(args.objects), "candidates_per_object": args.n, "protocol": "scenediffuser",
                          "backend": "mujoco", "variants": rows, "machine": machine_name(), "command": command_line(),
                          "date": today()})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
