"""``sdjax-synth``: build a physics-validated grasp dataset (sdjax format + MultiDex point-cloud pickles).

    sdjax-synth --preset small --out runs/data/small
    sdjax-synth --preset multidex_like --out runs/data/multidex_like --sim mjx

Per object it synthesizes candidates in batches (``sdjax.synth``, jit + vmap), tests each with the physics grasp test
(protocol ``scenediffuser`` filters; the ``strict`` verdict is stored too) and restarts with new batches until
``--per-object`` candidates pass or ``--max-candidates`` were tried. Outputs in ``--out``:

* ``grasps.npz``: every candidate tried (object frame, identity object rotation) with ``success_scenediffuser`` and
  ``success_strict``; training keeps the rows with ``success_scenediffuser`` (``load_grasp_dataset``). Its metadata
  holds the settings, the command and the statistics.
* ``object_pcds.pkl`` / ``object_pcds_nors.pkl``: {object name: (4096, 3) / (4096, 6)} in MultiDex's layout.
* ``stats.json``: the statistics printed at the end; ``parts/<object>.npz``: per-object shards (``--resume`` skips
  objects whose shard was made with the same settings).
* ``--results PATH`` also merges the statistics into a results JSON (``docs/results/grasp_data.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path


def expand_objects(names) -> tuple[str, ...]:
    """``--objects`` values as library names: a split name ("seen", "unseen", "all") stands for its objects, in the
    library's order; other names are kept (duplicates dropped, first occurrence kept)."""
    from sdjax.data.objects import list_objects

    out: list[str] = []
    for n in names:
        for m in (list_objects(n) if n in ("seen", "unseen", "all") else [n]):
            if m not in out:
                out.append(m)
    return tuple(out)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sdjax-synth", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--preset", default="small", choices=("small", "multidex_like"), help="named settings")
    p.add_argument("--out", default=None, help="output folder (required unless --markdown)")
    p.add_argument("--objects", nargs="*", default=None,
                   help="library object names, or a split name (seen, unseen, all) for all of its objects, e.g. "
                        "`--objects seen` for the 48 training objects (default: the preset's)")
    p.add_argument("--per-object", type=int, default=None, help="validated grasps wanted per object")
    p.add_argument("--batch", type=int, default=None, help="candidates per synthesis batch")
    p.add_argument("--steps", type=int, default=None, help="optimisation steps per candidate")
    p.add_argument("--init-distance", choices=("radius", "support"), default=None,
                   help="initial palm distance measured from the object's bounding sphere or from its supporting "
                        "plane in the approach direction (default: the preset's)")
    p.add_argument("--init-roll", choices=("uniform", "aligned"), default=None,
                   help="initial roll of the hand about the approach: uniform, or fingers curling along the object's "
                        "thinnest extent across the approach (default: the preset's)")
    p.add_argument("--close-steps", type=int, default=None, metavar="N",
                   help="iterations of kinematic finger closing after the optimisation, 0.02 rad each: every "
                        "flexion joint curls until a link it moves touches the object (0: off; default: the "
                        "preset's)")
    p.add_argument("--max-candidates", type=int, default=None, help="candidate budget per object")
    p.add_argument("--seed", type=int, default=None, help="base seed")
    p.add_argument("--sim", choices=("mujoco", "mjx"), default=None, help="physics backend of the filter")
    p.add_argument("--workers", type=int, default=None, help="processes for --sim mujoco (default: all cores)")
    p.add_argument("--strict-on", choices=("all", "validated"), default=None,
                   help="test the strict protocol on every candidate or only on validated ones")
    p.add_argument("--allocation", choices=("fixed", "adaptive"), default=None,
                   help="round sizes: BATCH new candidates per unfinished object, or one piece bucket per round with "
                        "CHUNK rows shared by need (the MJX default)")
    p.add_argument("--round-size", type=int, default=None,
                   help="candidates per unfinished object and round under --allocation fixed (default: BATCH); the "
                        "candidates are those of BATCH-sized blocks either way, so a GPU preset can run on a CPU in "
                        "short rounds, e.g. --sim mujoco --allocation fixed --round-size 16")
    p.add_argument("--chunk", type=int, default=None, help="rows per MJX physics batch (adaptive allocation)")
    p.add_argument("--no-mjx-stream", action="store_true",
                   help="MJX filter with full rollouts instead of the early-exit slot stream (same verdict rule)")
    p.add_argument("--no-pipeline", action="store_true",
                   help="--sim mujoco: wait for each round's physics before synthesizing the next (by default the next "
                        "round synthesizes while the process pool tests the last one)")
    p.add_argument("--mjx-impl", choices=("jax", "warp"), default=None,
                   help="MJX filter implementation: jax (default) or warp (MuJoCo Warp, needs warp-lang; full rollouts)")
    p.add_argument("--filter-protocol", default=None, metavar="SPEC",
                   help="the filter's grasp test: scenediffuser (default) or a variant with other simulation "
                        "settings, e.g. scenediffuser:substeps=4 (docs/performance.md compares their verdicts); "
                        "stored in the dataset's settings")
    p.add_argument("--resume", action="store_true",
                   help="continue the shards in OUT/parts made with the same settings (finished objects are kept)")
    p.add_argument("--time-budget", type=float, default=None, metavar="S",
                   help="start no synthesis round that would end after S seconds; --resume continues later")
    p.add_argument("--results", default=None, help="merge the statistics into this results JSON")
    p.add_argument("--figure", metavar="PNG", default=None,
                   help="also draw validated grasps of the assembled dataset, one per object for up to 8 objects "
                        "spread over the object list, into this PNG (matplotlib, offscreen)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--markdown", metavar="RESULTS_JSON", default=None,
                   help="only print the markdown statistics table of a results JSON and exit")
    return p


def config_from_args(args: argparse.Namespace):
    from sdjax.synth import PRESETS

    cfg = PRESETS[args.preset]
    kw = {}
    for flag, field in (("objects", "objects"), ("per_object", "per_object"), ("batch", "batch"),
                        ("max_candidates", "max_candidates"), ("seed", "seed"), ("sim", "sim_backend"),
                        ("workers", "workers"), ("strict_on", "strict_on"), ("allocation", "allocation"),
                        ("chunk", "chunk"), ("round_size", "round_size"), ("mjx_impl", "mjx_impl"),
                        ("filter_protocol", "filter_protocol")):
        v = getattr(args, flag)
        if v is not None:
            kw[field] = expand_objects(v) if field == "objects" else v
    synth = {}
    if args.steps is not None:
        synth["num_steps"] = int(args.steps)
    if args.init_distance is not None:
        synth["init_distance"] = args.init_distance
    if args.init_roll is not None:
        synth["init_roll"] = args.init_roll
    if args.close_steps is not None:
        if args.close_steps < 0:
            raise SystemExit(f"sdjax-synth: --close-steps must be >= 0, got {args.close_steps}")
        synth["close_steps"] = int(args.close_steps)
    if synth:
        kw["synth"] = dataclasses.replace(cfg.synth, **synth)
    if args.no_mjx_stream:
        kw["mjx_stream"] = False
    if args.no_pipeline:
        kw["pipeline"] = False
    return cfg.replace(**kw)


def run(cfg, out_dir: str | Path, *, resume: bool = False, progress: bool = True, command: str = "",
        preset: str = "", time_budget: float | None = None) -> dict:
    """Run the pipeline for ``cfg`` into ``out_dir``; returns the statistics dict (also in ``stats.json``).

    ``time_budget`` (s): start no synthesis round that would end later; objects left unfinished are listed in the
    statistics (``unfinished``) and a later ``resume=True`` run continues them."""
    import numpy as np
    from tqdm import tqdm

    from sdjax.data import grasp_dataset as gd
    from sdjax.data import multidex, objects
    from sdjax.results import write_json
    from sdjax.robots import load_hand
    from sdjax.synth import (dataset_statistics, grasp_penetration, grasp_penetration_sdf, load_shard, save_shard,
                             settings_hash, shard_complete, shard_path, synthesize_objects)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(cfg.objects)
    if not names:
        raise ValueError("no objects selected")
    for n in names:
        objects.object_spec(n)  # fails early on unknown names
    h = settings_hash(cfg)
    hand = load_hand(cfg.hand)
    shards = {}
    for n in names:
        p = shard_path(out, n)
        if resume and p.exists():
            s = load_shard(p)
            if s.settings == h:
                shards[n] = s
                continue
            print(f"sdjax-synth: {p} was made with other settings ({s.settings} != {h}); redoing {n}")
    if resume and shards:
        done = sum(shard_complete(s, cfg) for s in shards.values())
        print(f"sdjax-synth: resuming, {len(shards)} of {len(names)} objects have shards ({done} finished)")
    target = cfg.per_object * len(names)
    capped = lambda ss: sum(min(s.num_validated, cfg.per_object) for s in ss)  # noqa: E731
    bar = tqdm(total=target, initial=capped(shards.values()), disable=not progress, unit="grasp",
               dynamic_ncols=True)
    latest = dict(shards)
    rounds: list[dict] = []

    def save(s):
        save_shard(shard_path(out, s.name), s)
        latest[s.name] = s

    def on_round(info):
        rounds.append(info)
        bar.update(capped(latest.values()) - bar.n)
        rate = info["validated"] / max(info["candidates"], 1)
        msg = (f"round {info['round']} {info['finished']}/{len(names)} objects done, pass {rate:.2f}, "
               f"strict queue {info['pending_strict']}")
        bar.set_postfix_str(msg)
        if not progress:  # one log line per round instead of the bar
            print(f"sdjax-synth: {msg}; {info['rows']} rows, {info['round_validated']} validated, synth "
                  f"{info['round_synth_s']:.1f} s, physics {info['round_sim_s']:.1f} s (compiles so far "
                  f"{info['compile_s']:.0f} s), {info['elapsed_s']:.0f} s elapsed", flush=True)

    shards = synthesize_objects(names, hand, cfg, shards=shards, save=save, time_budget=time_budget,
                                on_round=on_round)
    bar.update(capped(shards.values()) - bar.n)
    bar.close()
    unfinished = [n for n in names if not shard_complete(shards[n], cfg)]
    # Dataset of every candidate, in the order of cfg.objects.
    sl = [shards[n] for n in names]
    qpos = np.concatenate([s.qpos for s in sl])
    obj_names = np.concatenate([np.full(len(s.qpos), s.name) for s in sl])
    sd = np.concatenate([s.success_scenediffuser for s in sl])
    st = np.concatenate([s.success_strict for s in sl])
    pen, pen_sdf = [], []
    for s in sl:
        p, ps = np.full(len(s.qpos), np.nan), np.full(len(s.qpos), np.nan)
        m = s.success_scenediffuser
        o = objects.get_object(s.name)
        p[m] = grasp_penetration(hand, o, s.qpos[m])
        ps[m] = grasp_penetration_sdf(hand, o, s.qpos[m])
        pen.append(p)
        pen_sdf.append(ps)
    pen, pen_sdf = np.concatenate(pen), np.concatenate(pen_sdf)
    meta = {"source": "sdjax-synth", "preset": preset, "command": command, "frame": "object", "hand": cfg.hand,
            "settings_hash": h, "config": cfg.to_dict(),
            "rows": "all candidates; success_scenediffuser marks the physics-validated grasps",
            "strict_on": cfg.strict_on}
    ds = gd.make_grasp_dataset(qpos, obj_names, success_scenediffuser=sd, success_strict=st, metadata=meta)
    stats = dataset_statistics(ds, penetration=pen, penetration_sdf=pen_sdf)
    stats["synth_s"] = float(sum(s.synth_s for s in sl))
    stats["sim_s"] = float(sum(s.sim_s for s in sl))
    stats["strict_on"] = cfg.strict_on
    stats["strict_tested"] = int(sum(s.strict_tested.sum() for s in sl))
    stats["unfinished"] = unfinished
    stats["complete"] = not unfinished
    stats["run"] = _run_summary(rounds)
    ds = ds.replace(metadata={**meta, "stats": stats})
    gd.save_grasp_dataset(out / "grasps.npz", ds)
    multidex.write_object_pcds(out / "object_pcds.pkl", multidex.library_object_pcds(names, n_points=4096))
    multidex.write_object_pcds(out / "object_pcds_nors.pkl",
                               multidex.library_object_pcds(names, n_points=4096, with_normals=True),
                               with_normals=True)
    write_json(out / "stats.json", {"preset": preset, "command": command, **stats})
    return stats


def _run_summary(rounds: list[dict]) -> dict:
    """Timings of this run's rounds; the steady-state rate leaves out round 1 (it compiles the synthesizer)."""
    from sdjax.results import machine_name

    if not rounds:
        return {"rounds": 0}
    last, steady = rounds[-1], rounds[1:]
    val = sum(r["round_validated"] for r in steady)
    sim = sum(r["round_sim_s"] for r in steady)
    # wall seconds between rounds' verdicts where recorded (a pipelined run overlaps synthesis and physics)
    sec = (sum(r["round_wall_s"] for r in steady) if all("round_wall_s" in r for r in steady)
           else sim + sum(r["round_synth_s"] for r in steady))
    return {"rounds": len(rounds), "machine": machine_name(), "elapsed_s": last["elapsed_s"],
            "compile_s": last["compile_s"], "synth_s": last["synth_s"], "sim_s": last["sim_s"],
            "validated": sum(r["round_validated"] for r in rounds), "candidates": sum(r["rows"] for r in rounds),
            "steady_validated_per_s": val / sec if sec > 0 else None,
            "steady_tests_per_s": sum(r["rows"] for r in steady) / sim if sim > 0 else None}


def print_statistics(stats: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"sdjax-synth: {stats['grasps_total']} validated grasps of {stats['candidates']} candidates")
    for c in ("object", "validated", "candidates", "pass rate"):
        t.add_column(c, justify="right" if c != "object" else "left")
    for o, n in stats["grasps_per_object"].items():
        c = stats["candidates_per_object"][o]
        t.add_row(o, str(n), str(c), f"{n / c:.2f}" if c else "-")
    con = Console()
    con.print(t)
    js = stats["joint_std_rad"]
    con.print(f"candidate pass rate {stats['candidate_pass_rate']:.3f} (scenediffuser), strict "
              f"{stats['strict_pass_rate']:.3f} of candidates ({stats['strict_on']}); diversity "
              f"{stats['diversity_rad']:.3f} rad (mean per-object per-joint std; SceneDiffuser 0.05-0.34); "
              f"penetration {stats['penetration_mm']:.2f} mm mean, {stats['penetration_mm_max']:.2f} mm max")
    if js:
        con.print("per-joint std (rad, validated, pooled): " + " ".join(f"{v:.2f}" for v in js))
    con.print(f"synthesis {stats['synth_s']:.1f} s, physics {stats['sim_s']:.1f} s")


def markdown_table(rec: dict) -> str:
    """Markdown statistics of a results record (``docs/results/grasp_data.json``), one section per preset, for
    docs/data.md."""
    # (a record of rates alone, as bench_synth.py writes into a new file, has no dataset section)
    entries = rec.get("presets") or ({rec.get("preset", "?"): rec} if "grasps_total" in rec else {})
    out = []
    for name, e in entries.items():
        out.append(_preset_markdown(name, e))
    rates = rec.get("synth_validated_per_s") or {}
    firsts = {m: e for m, e in (rec.get("synth_bench") or {}).items() if m.endswith(" first round")}
    if rates or firsts:
        tab = ["| machine | validated grasps/s (`evals/bench_synth.py`) | source |", "|---|---|---|"]
        for m, v in rates.items():
            tab.append(f"| {m} | {v:.3f} | {_rate_source((rec.get('synth_bench') or {}).get(m, {}))} |")
        for m, e in firsts.items():
            tab.append(f"| {m} | {e['validated_per_s']:.3f} | {_first_round_source(e)} |")
        out.append("\n".join(tab))
    return "\n\n".join(out)


def _rate_source(src: dict) -> str:
    """Where a ``synth_validated_per_s`` figure came from (its ``synth_bench`` record)."""
    if src.get("source") == "sdjax-synth run":
        return (f"steady state of the `{src.get('preset')}` run ({src.get('rounds')} rounds, "
                f"{src.get('tests_per_s') or float('nan'):.1f} grasp tests/s)")
    if src.get("source") == "sdjax-synth log":
        return (f"rounds 2-{src.get('rounds')} of an `sdjax-synth` log (`{src.get('log')}`: {src.get('validated')} "
                f"validated in {src.get('wall_s') or float('nan'):.0f} s, {src.get('tests_per_s') or float('nan'):.1f} "
                f"grasp tests/s)")
    return f"{src.get('batches', '?')} timed batches of {src.get('batch', '?')} on {src.get('objects', '?')}"


def _first_round_source(e: dict) -> str:
    """How a one-round rate (``synth_bench["<machine> first round"]``) was made, and why it is not a steady state."""
    return (f"the only round of a `{e.get('preset')}` run: {e.get('validated')} validated of {e.get('candidates')} "
            f"candidates in {e.get('synth_s', 0):.1f} s synthesis (its compile included) + {e.get('sim_s', 0):.1f} s "
            f"physics ({e.get('compile_s', 0):.1f} s of physics compiles apart); not a steady state")


def _preset_markdown(name: str, rec: dict) -> str:
    state = "" if rec.get("complete", True) else f" **Unfinished** ({len(rec.get('unfinished', []))} objects short)."
    lines = [f"**Preset `{name}`**: command `{rec.get('command', '?')}`, machine {rec.get('machine', '?')}, "
             f"{rec.get('date', '?')}.{state}", ""]
    cand = rec.get("candidates_per_object") or {}
    lines += ["| object | validated grasps | candidates | pass rate |", "|---|---|---|---|"]
    for o, n in (rec.get("grasps_per_object") or {}).items():
        c = cand.get(o)
        lines.append(f"| {o} | {n} | {c} | {n / c:.2f} |" if c else f"| {o} | {n} | - | - |")
    lines += ["", "| metric | value |", "|---|---|",
              f"| objects | {rec['objects']} |", f"| validated grasps (total / min per object) | {rec['grasps_total']} /"
              f" {rec['grasps_per_object_min']} |",
              f"| candidates | {rec.get('candidates', '?')} |",
              f"| candidate pass rate (scenediffuser) | {rec['candidate_pass_rate']:.3f} |",
              f"| strict pass rate (of candidates; strict tested on {rec.get('strict_tested', '?')} rows) | "
              f"{rec.get('strict_pass_rate', float('nan')):.3f} |",
              f"| joint diversity (rad; SceneDiffuser 0.05-0.34) | {rec['diversity_rad']:.3f} |",
              f"| penetration (mm, mean / max over validated; nearest-point rule) | {rec['penetration_mm']:.2f} / "
              f"{rec.get('penetration_mm_max', float('nan')):.2f} |"]
    if rec.get("penetration_sdf_mm") is not None:
        lines.append(f"| penetration by the objects' SDF (mm, mean over validated) | {rec['penetration_sdf_mm']:.2f} |")
    return "\n".join(lines)


def merge_results(path: str | Path, stats: dict, *, preset: str, command: str) -> dict:
    """Merge the dataset statistics into a results JSON under ``presets[preset]``; the top-level keys the issue
    names (objects, grasps_total, ...) describe the default dataset (``multidex_like``), or whichever preset the
    file describes until that one exists. Other keys (``synth_validated_per_s``, ...) are kept."""
    from sdjax.results import machine_name, read_json, today, write_json

    rec = read_json(path, default={}) or {}
    entry = {k: stats[k] for k in ("objects", "grasps_total", "grasps_per_object_min", "candidate_pass_rate",
                                   "diversity_rad", "penetration_mm")}
    entry.update(preset=preset, candidates=stats["candidates"], grasps_per_object=stats["grasps_per_object"],
                 strict_pass_rate=stats["strict_pass_rate"], penetration_mm_max=stats["penetration_mm_max"],
                 joint_std_rad=stats["joint_std_rad"], synth_s=stats["synth_s"], sim_s=stats["sim_s"],
                 candidates_per_object=stats.get("candidates_per_object"), complete=stats.get("complete", True),
                 unfinished=stats.get("unfinished", []),
                 strict_tested=stats.get("strict_tested"), run=stats.get("run"),
                 **({"penetration_sdf_mm": stats["penetration_sdf_mm"]} if "penetration_sdf_mm" in stats else {}),
                 machine=(stats.get("run") or {}).get("machine") or machine_name(), command=command, date=today())
    presets = rec.setdefault("presets", {})
    if rec.get("preset") and rec["preset"] not in presets:  # a file written before presets were kept apart
        presets[rec["preset"]] = {k: v for k, v in rec.items() if k not in ("presets", "synth_validated_per_s",
                                                                            "synth_bench")}
    presets[preset] = entry
    if preset == "multidex_like" or rec.get("preset") in (None, preset):
        rec.update(entry)
    rec.setdefault("synth_validated_per_s", {})
    write_json(path, rec)
    return rec


def dataset_figure(dataset: str | Path, out_path: str | Path, *, n: int = 8, title: str | None = None) -> bool:
    """Draw the first validated (``scenediffuser``) grasp of up to ``n`` objects of a synthesized dataset, spread
    evenly over its (sorted) object names, as a ``sdjax.viz.figures.grasp_grid`` PNG. Returns False when it holds no
    validated grasp."""
    import numpy as np

    from sdjax.data import grasp_dataset as gd
    from sdjax.viz.figures import grasp_grid

    ds = gd.load_grasp_dataset(dataset)
    ok = np.ones(len(ds.qpos), bool) if ds.success_scenediffuser is None else np.asarray(ds.success_scenediffuser)
    if not ok.any():
        return False
    if not np.allclose(ds.object_rot_mat, np.eye(3), atol=1e-6):
        raise ValueError(f"{dataset}: dataset_figure expects grasps in the object frame (identity object_rot_mat)")
    names = sorted(set(ds.object_name[ok].tolist()))
    pick = [names[int(i)] for i in np.unique(np.linspace(0, len(names) - 1, min(n, len(names))).round())]
    idx = np.array([int(np.flatnonzero((ds.object_name == o) & ok)[0]) for o in pick])
    res = {"kind": "grasps", "qpos": ds.qpos[idx], "object_name": ds.object_name[idx],
           "success": np.ones(len(idx), bool), "hand": str(ds.metadata.get("hand", "shadowhand"))}
    grasp_grid(res, out_path, indices=np.arange(len(idx)), n=len(idx), cols=4, title=title)
    return True


def main(argv: list[str] | None = None) -> int:
    from sdjax.results import command_line

    args = build_parser().parse_args(argv)
    if args.markdown:
        from sdjax.results import read_json

        print(markdown_table(read_json(args.markdown)))
        return 0
    if not args.out:
        sys.exit("sdjax-synth: --out is required")
    try:
        cfg = config_from_args(args)
    except ValueError as e:
        sys.exit(f"sdjax-synth: {e}")
    command = command_line() if argv is None else "sdjax-synth " + " ".join(argv)
    t0 = time.perf_counter()
    try:
        stats = run(cfg, args.out, resume=args.resume, progress=not args.no_progress, command=command,
                    preset=args.preset, time_budget=args.time_budget)
    except ValueError as e:
        sys.exit(f"sdjax-synth: {e}")
    stats["wall_s"] = time.perf_counter() - t0
    print_statistics(stats)
    print(f"wrote {Path(args.out) / 'grasps.npz'} ({time.perf_counter() - t0:.0f} s)")
    if args.results:
        merge_results(args.results, stats, preset=args.preset, command=command)
        print(f"merged statistics into {args.results}")
    if args.figure:
        if dataset_figure(Path(args.out) / "grasps.npz", args.figure, title=f"sdjax-synth --preset {args.preset}"):
            print(f"wrote {args.figure}")
        else:
            print("no validated grasps yet: no figure written")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
