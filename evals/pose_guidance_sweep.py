"""Which pose guidance works? Sweep guidance settings on one pose_scenes checkpoint, the same keys throughout.

Each ``--setting`` is one guided row: comma-separated ``key=value`` over

  units      normalised (the paper: the gradient is clipped per min-max unit) | physical (metres and radians)
  mode       div_var (the paper: no variance factor) | normal (times the posterior variance)
  scale      lambda (the paper: 2.5)
  collision  alpha_1 of A6 (1.0)        contact  alpha_2 of A7 (0.02)
  scene      weight of the sdjax scene-point term (0; see sdjax.tasks.human.scene_penetration_loss)
  joints     bounded (guided joint angles kept inside the training range) | free (the paper)
  near       A7 over this many room points nearest each body (0, the paper: over the fixed guide subset)
  margin     A7 dead zone in metres (0, the paper): contact vertices that close are not pulled further

``paper`` is the paper's guidance (every default). The unguided row is sampled once. The table gives the paper's
non-collision (scene points outside the body), the vertex-side score, the paper's contact at 0.02 m, and
contact_clean (contact with no vertex deeper than 0.02 m in the room SDF: the paper's contact also credits bodies
sunk into furniture), so a setting's trade-off is measured, not guessed.

    sdjax-train --exp pose_scenes --preset cpu --out runs/pose_cpu --train.steps 900
    python evals/pose_guidance_sweep.py --ckpt runs/pose_cpu --samples 250 \\
        --setting paper --setting units=physical,scale=0.5,contact=0.15,joints=bounded

Appends to ``docs/results/pose_guidance_sweep.json`` (``--out``; a list of runs; a rerun of the same checkpoint,
step, SDF grid, guide points, samples and settings replaces its own run), prints a markdown table and, for the
default ``--out``, re-renders docs/results_human.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sdjax.results import RESULTS_DIR, append_runs, command_line, machine_name, today

from experiments.pose_scenes import SWEEP_KEYS as KEYS
from experiments.pose_scenes import PAPER_SETTING, render_sweep, sweep_setting_name

# setting key -> (evaluate() argument, type of the value as written); the paper's values are PAPER_SETTING
SETTING_KEYS = {
    "units": ("guide_units", str),
    "mode": ("guide_mode", str),
    "scale": ("scale", float),
    "collision": ("collision_weight", float),
    "contact": ("contact_weight", float),
    "scene": ("scene_point_weight", float),
    "joints": ("guide_joint_bounds", str),
    "near": ("contact_near", int),
    "margin": ("contact_margin", float),
}
RUN_KEY = ("checkpoint", "train_step", "sdf_dim", "guide_points", "samples_per_room", "settings")
CHOICES = {"units": ("normalised", "physical"), "mode": ("div_var", "normal"), "joints": ("free", "bounded")}


def parse_setting(text: str) -> dict:
    """``"units=physical,scale=1000"`` (or ``"paper"``) -> the full setting {evaluate() argument: value}."""
    out = dict(PAPER_SETTING)
    text = text.strip()
    if text in ("", "paper"):
        return out
    for part in text.split(","):
        key, sep, val = part.partition("=")
        key = key.strip()
        if not sep or key not in SETTING_KEYS:
            raise ValueError(f"setting {text!r}: expected key=value pairs with keys {sorted(SETTING_KEYS)}, "
                             f"got {part!r}")
        arg, typ = SETTING_KEYS[key]
        try:
            v = typ(val.strip())
        except ValueError:
            kind = {float: "a number", int: "an integer", str: "a word"}[typ]
            raise ValueError(f"setting {text!r}: {key} needs {kind}, got {val!r}") from None
        if key in CHOICES and v not in CHOICES[key]:
            raise ValueError(f"setting {text!r}: {key} must be one of {CHOICES[key]}, got {v!r}")
        if typ in (float, int) and v < 0:
            raise ValueError(f"setting {text!r}: {key} must be >= 0, got {v}")
        out[arg] = (v == "bounded") if key == "joints" else v
    return out


def sweep_rows(evaluate, settings: list[dict], base_args: dict) -> tuple[dict, list[dict]]:
    """(unguided metrics, one row per setting) from ``evaluate(namespace) -> pose_scenes result dict``."""
    unguided, rows = None, []
    for s in settings:
        res = evaluate(argparse.Namespace(**base_args, **s))
        if unguided is None:
            unguided = {k: res["without_guidance"][k] for k in KEYS}
        rows.append({**s, **{k: res["with_guidance"][k] for k in KEYS}})
    return unguided, rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.split("\n")[2:10]))
    p.add_argument("--ckpt", required=True, help="a pose_scenes training output directory (holds checkpoints/)")
    p.add_argument("--setting", action="append", default=None,
                   help="one guided row: 'paper' or key=value pairs (repeatable; default: paper)")
    p.add_argument("--samples", type=int, default=250, help="samples per test room and setting")
    p.add_argument("--sample-batch", type=int, default=250, help="samples per sampler call")
    p.add_argument("--near-points", type=int, default=2048, help="room points the scene-point term looks at")
    p.add_argument("--max-rooms", type=int, default=0, help="first N test rooms (0 = all)")
    p.add_argument("--sdf-dim", type=int, default=0,
                   help="nodes per axis of the room SDF grid (guidance and non_collision_sdf); 0 = the checkpoint's")
    p.add_argument("--out", default=str(RESULTS_DIR / "pose_guidance_sweep.json"))
    a = p.parse_args(argv)
    try:
        settings = [parse_setting(s) for s in (a.setting or ["paper"])]
    except ValueError as e:
        p.error(f"--setting: {e}")

    from experiments import pose_scenes
    from sdjax import train

    loaded = train.load_checkpoint(a.ckpt)
    if loaded.cfg.name != "pose_scenes":
        p.error(f"--ckpt {a.ckpt} holds experiment {loaded.cfg.name!r}, not pose_scenes")
    if a.sdf_dim:
        import dataclasses

        loaded = dataclasses.replace(loaded, cfg=dataclasses.replace(
            loaded.cfg, data=dataclasses.replace(loaded.cfg.data, sdf_dim=a.sdf_dim)))
    base = dict(samples=a.samples, sample_batch=a.sample_batch, near_points=a.near_points, max_rooms=a.max_rooms,
                seed=0, results=False)
    unguided, rows = sweep_rows(lambda ns: pose_scenes.evaluate(loaded.cfg, loaded, ns), settings, base)
    rec = {"checkpoint": a.ckpt, "train_step": int(loaded.step), "samples_per_room": a.samples,
           "near_points": a.near_points, "sdf_dim": int(loaded.cfg.data.sdf_dim),
           "guide_points": int(loaded.cfg.data.guide_points), "without_guidance": unguided, "rows": rows,
           "machine": machine_name(), "command": command_line(), "date": today()}
    rec["settings"] = [sweep_setting_name(r, rec) for r in rows]
    # a rerun (same checkpoint, step, grid, guide points, samples and settings) replaces its own run; others stay
    append_runs(Path(a.out), [rec], key=RUN_KEY)
    print(render_sweep(rec))
    print(f"wrote {a.out}")
    if Path(a.out).resolve() == (RESULTS_DIR / "pose_guidance_sweep.json").resolve():
        print(f"wrote {pose_scenes.render_human_md()}")  # docs/results_human.md shows the sweeps
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
