"""grasp_multidex ablations as configs (appendix Tables A1-A3): scene encoder, eps-model attention, diffusion steps T
and guidance scale lambda, each row trained (or reused from runs/) and evaluated with the protocol of
``sdjax-eval --exp grasp_multidex`` (unseen objects x uniform SO(3) rotations, physics test, success / k-sigma /
diversity / penetration).

The grid is one-factor-at-a-time around a base configuration (the preset's encoder, cross-attention, T = 100):
``--grid encoder,attention,T,lambda`` gives one table per axis; axes joined by ``x`` form a product table
(``--grid Txlambda`` is Table A3's T x lambda grid). Rows of the encoder, attention and T tables are evaluated without
guidance (w/o opt.) and with ``--opt-lambda`` (w/ opt.); the lambda table varies lambda on the base checkpoint (no
retraining: lambda is a sampling setting). A training configuration (encoder, attention, T) is trained once into
``runs/grasp_ablation/<name>`` and reused by every row and every later run with the same settings; an evaluation
(checkpoint, lambda) is run once even when it appears in several tables.

Writes ``--out`` (default docs/results/grasp_ablation.json, with machine / command / date) and re-renders
docs/results_grasp.md (evals/render_grasp.py), where the paper's Table A1/A2/A3 numbers stand beside ours.

    python evals/grasp_ablation.py --quick                   # CPU, a few minutes: tiny models, 3 objects x 4 grasps
    python evals/grasp_ablation.py --preset h100 --sim mjx   # the GPU run (evals/device/grasp_ablation_h100.sh)
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

AXES = ("encoder", "attention", "T", "lambda")
AXIS_VALUES = {"encoder": ("pointnet", "pointnet2"), "attention": ("cross", "self"), "T": (30, 100, 500, 1000),
               "lambda": (0.0, 0.1, 0.5, 1.0)}
DEFAULT_GRID = "encoder,attention,T,lambda"
QUICK = {"preset": "demo", "steps": 200, "per_object": 4, "n_objects": 3, "sim": "mujoco",
         "dataset": "assets/grasps_small/grasps.npz",
         # on top of the demo preset: PointNet++ on 512 points trains at ~10 samples/s on a busy 2-core CPU
         "overrides": {"train.batch_size": 16, "model.n_points": 256, "data.num_points": 256}}

# Paper numbers (reference section 10): success % at sigma / 2 sigma / 3 sigma / all, diversity (rad), coll. (mm).
# Tables A1 / A2 have no 3 sigma column (None). Note: A1's PointNet rows equal A2's CrossAttn rows, and A1's
# PointNet++ rows equal A3's T = 1000 rows (w/o and lambda = 1.0), so A1/A2 were most likely run at T = 1000 with
# lambda = 1.0 (the appendix's D.3 grasp scale); "w/ opt." is keyed as lambda = 1.0 below.
PAPER_A1 = {("pointnet", 0.0): (70.65, 71.25, None, 71.25, 0.0718, 17.34),
            ("pointnet", 1.0): (71.27, 70.32, None, 69.84, 0.0838, 14.61),
            ("pointnet2", 0.0): (56.47, 66.29, None, 66.25, 0.1568, 18.53),
            ("pointnet2", 1.0): (64.33, 60.51, None, 59.53, 0.1670, 14.37)}
PAPER_A2 = {("cross", 0.0): (70.65, 71.25, None, 71.25, 0.0718, 17.34),
            ("cross", 1.0): (71.27, 70.32, None, 69.84, 0.0838, 14.61),
            ("self", 0.0): (74.27, 75.94, None, 75.94, 0.0535, 16.49),
            ("self", 1.0): (72.01, 71.56, None, 71.09, 0.0605, 13.94)}
PAPER_A3 = {(30, 0.0): (0.00, 60.01, 50.94, 48.13, 0.3418, 21.19), (30, 0.1): (0.00, 58.72, 54.90, 51.09, 0.3415, 19.96),
            (30, 0.5): (0.00, 64.24, 51.63, 47.81, 0.3397, 17.41), (30, 1.0): (0.00, 60.41, 48.76, 43.59, 0.3393, 16.05),
            (100, 0.0): (0.00, 66.62, 60.12, 58.91, 0.2865, 19.07), (100, 0.1): (0.00, 66.54, 60.60, 59.53, 0.2836, 17.55),
            (100, 0.5): (0.00, 61.23, 56.71, 53.75, 0.2898, 14.63), (100, 1.0): (0.00, 56.79, 53.13, 48.91, 0.2920, 14.53),
            (500, 0.0): (75.00, 67.50, 67.34, 67.34, 0.1753, 19.29), (500, 0.1): (68.56, 65.19, 65.00, 65.00, 0.1733, 17.68),
            (500, 0.5): (62.83, 60.25, 58.94, 58.75, 0.1814, 15.12), (500, 1.0): (62.21, 57.76, 55.17, 54.37, 0.1872, 14.36),
            (1000, 0.0): (56.47, 66.29, 66.26, 66.25, 0.1568, 18.53),
            (1000, 0.1): (73.24, 71.43, 71.04, 71.09, 0.1572, 16.88),
            (1000, 0.5): (70.18, 65.99, 65.55, 65.62, 0.1611, 14.37),
            (1000, 1.0): (64.33, 60.51, 59.61, 59.53, 0.1670, 14.37)}
PAPER_KEYS = ("success_1sigma", "success_2sigma", "success_3sigma", "success_all", "diversity_rad", "penetration_mm")


@dataclasses.dataclass(frozen=True)
class Row:
    """One table row: a training configuration (encoder, attention, T) sampled with guidance scale ``lam``."""

    table: str  # the grid group it belongs to, e.g. "encoder" or "Txlambda"
    encoder: str
    attention: str
    T: int
    lam: float

    @property
    def train_key(self) -> tuple:
        return (self.encoder, self.attention, self.T)

    @property
    def eval_key(self) -> tuple:
        return (self.encoder, self.attention, self.T, self.lam)

    def overrides(self) -> dict:
        return {"model.encoder": self.encoder, "model.attention": self.attention, "diffusion.steps": self.T}


def parse_grid(spec: str) -> list[tuple[str, ...]]:
    """``"encoder,attention,Txlambda"`` -> [("encoder",), ("attention",), ("T", "lambda")]."""
    groups = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        axes = tuple(a.strip() for a in part.split("x"))
        bad = [a for a in axes if a not in AXES]
        if bad or len(set(axes)) != len(axes):
            raise ValueError(f"--grid: bad group {part!r} (axes: {', '.join(AXES)}; join axes with x for a product, "
                             "e.g. Txlambda)")
        groups.append(axes)
    if not groups:
        raise ValueError("--grid: no axes given")
    return groups


def parse_values(items: list[str] | None) -> dict:
    """``["T=30,100", "lambda=0,0.5"]`` -> {"T": (30, 100), "lambda": (0.0, 0.5)}."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ValueError(f"--values: expected AXIS=v1,v2 (axes {', '.join(AXES)}), got {it!r}")
        axis, vals = it.split("=", 1)
        if axis not in AXES:
            raise ValueError(f"--values: unknown axis {axis!r}; axes: {', '.join(AXES)}")
        cast = {"T": int, "lambda": float}.get(axis, str)
        out[axis] = tuple(cast(v) for v in vals.split(",") if v)
        if axis in ("encoder", "attention"):
            bad = [v for v in out[axis] if v not in AXIS_VALUES[axis]]
            if bad:
                raise ValueError(f"--values {axis}: unknown {bad}; expected {AXIS_VALUES[axis]}")
    return out


def build_grid(spec: str = DEFAULT_GRID, *, base: dict | None = None, opt_lambda: float = 1.0,
               values: dict | None = None, max_rows: int | None = None) -> list[Row]:
    """The rows of the chosen grid, in order. ``base``: {"encoder", "attention", "T"} of the base configuration
    (default pointnet2 / cross / 100); ``values`` overrides an axis's values; ``max_rows`` keeps the first rows."""
    b = {"encoder": "pointnet2", "attention": "cross", "T": 100, **(base or {})}
    vals = {**AXIS_VALUES, **(values or {})}
    rows: list[Row] = []
    for axes in parse_grid(spec):
        name = "x".join(axes)
        lams = vals["lambda"] if "lambda" in axes else tuple(dict.fromkeys((0.0, float(opt_lambda))))
        trained = [a for a in axes if a != "lambda"]
        for combo in itertools.product(*(vals[a] for a in trained)):
            cfg = {**b, **dict(zip(trained, combo))}
            for lam in lams:
                rows.append(Row(name, cfg["encoder"], cfg["attention"], int(cfg["T"]), float(lam)))
    if max_rows is not None and max_rows >= 0:
        rows = rows[:max_rows]
    return rows


def paper_numbers(row: Row) -> dict | None:
    """The paper's numbers for this row where the reference has them (Table A1 / A2 / A3)."""
    axes = row.table.split("x")
    if axes == ["encoder"]:
        v, src = PAPER_A1.get((row.encoder, row.lam)), "A1"
    elif axes == ["attention"]:
        v, src = PAPER_A2.get((row.attention, row.lam)), "A2"
    elif set(axes) <= {"T", "lambda"}:
        v, src = PAPER_A3.get((row.T, row.lam)), "A3"
    else:
        v, src = None, None
    if v is None:
        return None
    return {"table": src, **{k: x for k, x in zip(PAPER_KEYS, v)}}


def run_name(preset: str | None, cfg) -> str:
    """Checkpoint folder name of a training configuration: readable fields plus a hash of the whole config (any
    other difference, e.g. a dataset or a quick-size override, gives another folder; the time limit does not)."""
    from sdjax import config as config_lib

    d = config_lib.to_dict(cfg)
    d["train"] = {k: v for k, v in d["train"].items() if k not in ("time_limit_s", "log_every", "ckpt_every")}
    h = hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:6]
    return (f"{preset or 'default'}_{cfg.model.encoder}_{cfg.model.attention}_T{cfg.diffusion.steps}_"
            f"s{cfg.train.steps}_{h}")


def train_config(preset: str | None, key: tuple, steps: int | None, dataset: str | None, extra: dict | None = None):
    import experiments

    enc, attn, T = key
    ov = {"model.encoder": enc, "model.attention": attn, "diffusion.steps": int(T), **(extra or {})}
    if steps is not None:
        ov["train.steps"] = int(steps)
    if dataset:
        ov["data.dataset"] = str(dataset)
    return experiments.load_config("grasp_multidex", preset, ov)


def train_or_reuse(cfg, out_dir: Path, log=print) -> dict:
    """Train ``cfg`` into ``out_dir`` unless a checkpoint at ``cfg.train.steps`` is there (then reuse it; a partial
    one is resumed). Returns {"dir", "step", "reused", "train_s", "final_loss"}."""
    import experiments
    from sdjax import checkpoint as ckpt
    from sdjax import train as train_lib

    have = ckpt.latest_step(out_dir)
    if have is not None and have >= cfg.train.steps:
        log(f"reuse {out_dir} (step {have})")
        return {"dir": str(out_dir), "step": int(have), "reused": True, "train_s": 0.0,
                "final_loss": _final_loss(out_dir)}
    log(f"train {out_dir}: encoder {cfg.model.encoder}, attention {cfg.model.attention}, T {cfg.diffusion.steps}, "
        f"{cfg.train.steps} steps" + (f" (resume from {have})" if have else ""))
    data = experiments.get("grasp_multidex").train_data(cfg)
    t0 = time.perf_counter()
    res = train_lib.train(cfg, data, out_dir=out_dir, resume=True, progress=False)
    dt = time.perf_counter() - t0
    loss = res.history[-1]["loss"] if res.history else float("nan")
    log(f"  trained to step {int(res.state.step)} in {dt:.1f} s, final loss {loss:.4f}")
    return {"dir": str(out_dir), "step": int(res.state.step), "reused": False, "train_s": dt, "final_loss": loss}


def _final_loss(out_dir: Path) -> float:
    p = Path(out_dir) / "metrics.jsonl"
    if not p.exists():
        return float("nan")
    lines = [ln for ln in p.read_text().splitlines() if ln.strip()]
    return float(json.loads(lines[-1])["loss"]) if lines else float("nan")


def evaluate_many(items: list[tuple], names: list[str], per_object: int, *, sim: str = "mujoco",
                  protocols=("scenediffuser",), seed: int = 0, workers: int | None = None, clip: float = 0.1,
                  log=print) -> dict:
    """The ``sdjax-eval --exp grasp_multidex`` protocol for several (checkpoint, guidance) settings at once.

    ``items``: [(key, loaded, scale)], ``scale`` a float lambda or a callable lambda(t). Every setting samples
    ``per_object`` grasps per object with the same seed (same SO(3) rotations and noise); then, per protocol, the
    grasps of all settings and objects are physics-tested in one ``evaluate_grasps_multi`` call (hulls padded to a
    shared structure: one MJX compile per piece bucket, not one per object and setting).
    Returns {key: {protocol: metrics, "per_object": {protocol: ...}, "timing": ...}}.
    """
    import experiments
    from sdjax.data import objects
    from sdjax.robots import build_kinematics, load_hand
    from sdjax.sim import evaluate_grasps_multi, get_protocol

    gm = experiments.get("grasp_multidex")
    hand_name = items[0][1].cfg.data.hand
    hand = load_hand(hand_name)
    kin = build_kinematics(hand)
    grasps, timing = {}, {}
    for key, loaded, scale in items:
        t: dict = {}
        grasps[key] = gm.sample_grasps(loaded.cfg, loaded, names, per_object, guidance_scale=scale, seed=seed,
                                       clip=clip, timing=t, clip_x0=1.0)
        timing[key] = {"sample_s": t["sample_s"], "compile_and_sample_s": t["compile_and_sample_s"]}
    log(f"  sampled {len(items)} settings x {len(names) * per_object} grasps; physics test ({sim})")
    success = {(key, proto): np.zeros(len(g["qpos"]), bool) for key, g in grasps.items() for proto in protocols}
    sim_s = {proto: 0.0 for proto in protocols}
    objs = objects.get_objects(names)
    pos = {n: i for i, n in enumerate(names)}
    q = np.concatenate([g["qpos"] for g in grasps.values()])
    oi = np.concatenate([[pos[n] for n in g["object_name"]] for g in grasps.values()]).astype(np.int64)
    for proto in protocols:
        t0 = time.perf_counter()
        # every setting's grasps of every object in one call (shared MJX programs: one compile per piece bucket)
        v = evaluate_grasps_multi(hand, objs, q, oi, protocol=get_protocol(proto), backend=sim, workers=workers)
        i = 0
        for key, g in grasps.items():
            k = len(g["qpos"])
            success[(key, proto)][:] = v.success[i:i + k]
            i += k
        sim_s[proto] += time.perf_counter() - t0
    out = {}
    for key, loaded, _ in items:
        g = grasps[key]
        mu = np.asarray(loaded.meta.get("joint_mean", np.zeros(24)))
        sd = np.asarray(loaded.meta.get("joint_std", np.ones(24)))
        ev: dict = {"timing": {**timing[key], **{f"simulate_s_{p}_all_settings": sim_s[p] for p in protocols}}}
        for proto in protocols:
            m = gm.summarize(kin, g["qpos"], g["object_name"], success[(key, proto)], names, mu, sd)
            ev.setdefault("per_object", {})[proto] = m.pop("per_object")
            ev[proto] = m
        out[key] = ev
    return out


def evaluate_scale(loaded, names: list[str], per_object: int, scale, **kw) -> dict:
    """:func:`evaluate_many` for one setting."""
    return evaluate_many([("one", loaded, scale)], names, per_object, **kw)["one"]


def resolve_objects(cfg, objects: list[str] | None, n_objects: int | None) -> list[str]:
    import experiments

    _, unseen = experiments.get("grasp_multidex")._split_objects(cfg.data.split)
    names = list(objects) if objects else list(unseen)
    return names[:n_objects] if n_objects else names


def run(args, log=print) -> dict:
    from sdjax import results, train as train_lib

    preset = args.preset
    rows = build_grid(args.grid, base={"encoder": args.base_encoder, "attention": "cross", "T": args.base_T},
                      opt_lambda=args.opt_lambda, values=parse_values(args.values), max_rows=args.max_rows)
    log(f"{len(rows)} rows, {len({r.train_key for r in rows})} training configurations, "
        f"{len({r.eval_key for r in rows})} evaluations")
    runs_root = Path(args.runs)
    t_all = time.perf_counter()
    ckpts: dict = {}
    for row in rows:
        if row.train_key not in ckpts:
            extra = dict(QUICK["overrides"]) if args.quick else {}
            if args.train_time:
                extra["train.time_limit_s"] = args.train_time
            cfg = train_config(preset, row.train_key, args.steps, args.dataset, extra)
            out_dir = runs_root / run_name(preset, cfg)
            ckpts[row.train_key] = {**train_or_reuse(cfg, out_dir, log), "encoder": row.encoder,
                                    "attention": row.attention, "T": row.T}
    t_train = time.perf_counter() - t_all
    loaded = {k: train_lib.load_checkpoint(c["dir"]) for k, c in ckpts.items()}
    names = resolve_objects(next(iter(loaded.values())).cfg, args.objects, args.n_objects)
    keys = list(dict.fromkeys(r.eval_key for r in rows))
    log(f"evaluating {len(keys)} settings on {len(names)} objects x {args.per_object}: {', '.join(names)}")
    t0 = time.perf_counter()
    evals = evaluate_many([(k, loaded[k[:3]], k[3]) for k in keys], names, args.per_object, sim=args.sim,
                          protocols=tuple(args.protocol), seed=args.seed, workers=args.workers, log=log)
    t_eval = time.perf_counter() - t0
    for k in keys:
        m = evals[k][args.protocol[0]]
        log(f"  {k[0]}/{k[1]}/T={k[2]} lambda={k[3]}: success {100 * m['success_all']:.1f} %, "
            f"div {m['diversity_rad']:.4f} rad, pen {m['penetration_mm']:.2f} mm")
    tables: dict = {}
    for row in rows:
        ev = evals[row.eval_key]
        rec = {"encoder": row.encoder, "attention": row.attention, "T": row.T, "lambda": row.lam,
               "checkpoint": ckpts[row.train_key]["dir"], **{p: ev[p] for p in args.protocol},
               "timing": ev["timing"]}
        if args.keep_per_object:
            rec["per_object"] = ev["per_object"]
        pn = paper_numbers(row)
        if pn:
            rec["paper"] = pn
        tables.setdefault(row.table, []).append(rec)
    return results.stamp({
        "experiment": "grasp_ablation", "grid": args.grid, "preset": preset, "quick": bool(args.quick),
        "train_steps": args.steps, "train_overrides": dict(QUICK["overrides"]) if args.quick else {},
        "dataset": args.dataset, "objects": names, "per_object": args.per_object,
        "backend": args.sim, "protocols": list(args.protocol), "opt_lambda": args.opt_lambda, "seed": args.seed,
        "base": {"encoder": args.base_encoder, "attention": "cross", "T": args.base_T},
        "checkpoints": [{k: v for k, v in c.items()} for c in ckpts.values()], "tables": tables,
        "wall_s": time.perf_counter() - t_all, "train_wall_s": t_train, "eval_wall_s": t_eval})


def merge_records(old: dict, new: dict) -> dict:
    """``new`` with the tables of ``old`` that ``new`` does not redo (``--merge``: a grid run in parts, e.g. on two
    device calls). Both must share objects, grasps per object, backend and seed."""
    same = ("objects", "per_object", "backend", "seed", "protocols")
    diff = [k for k in same if old.get(k) != new.get(k)]
    if diff:
        raise ValueError(f"--merge: {', '.join(diff)} differ from the existing {diff[0]}={old.get(diff[0])!r}; "
                         "rerun with the same settings or write to another --out")
    out = dict(new)
    out["tables"] = {**{k: v for k, v in old["tables"].items() if k not in new["tables"]}, **new["tables"]}
    dirs = {c["dir"] for c in new["checkpoints"]}
    out["checkpoints"] = [c for c in old["checkpoints"] if c["dir"] not in dirs] + new["checkpoints"]
    out["grid"] = ",".join(out["tables"])
    out["parts"] = old.get("parts", [{"command": old["command"], "grid": old["grid"], "wall_s": old["wall_s"]}]) + [
        {"command": new["command"], "grid": new["grid"], "wall_s": new["wall_s"]}]
    out["wall_s"] = sum(p["wall_s"] for p in out["parts"])
    return out


def print_tables(rec: dict) -> None:
    proto = rec["protocols"][0]
    for name, rows in rec["tables"].items():
        print(f"\n== {name} ({proto}; {len(rec['objects'])} objects x {rec['per_object']}, {rec['backend']})")
        print(f"{'encoder':10s} {'attn':5s} {'T':>5s} {'lambda':>6s} {'all %':>7s} {'div':>7s} {'pen mm':>7s} "
              f"{'paper all':>9s}")
        for r in rows:
            m, p = r[proto], r.get("paper") or {}
            pa = f"{p['success_all']:.2f}" if p else "-"
            print(f"{r['encoder']:10s} {r['attention']:5s} {r['T']:5d} {r['lambda']:6.2f} {100 * m['success_all']:7.2f} "
                  f"{m['diversity_rad']:7.4f} {m['penetration_mm']:7.2f} {pa:>9s}")


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python evals/grasp_ablation.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--grid", default=DEFAULT_GRID,
                   help="comma-separated groups of axes (encoder, attention, T, lambda); axes joined by x form a "
                        f"product table, e.g. Txlambda = Table A3 (default {DEFAULT_GRID})")
    p.add_argument("--values", nargs="*", default=None, metavar="AXIS=V1,V2",
                   help="restrict an axis's values, e.g. T=30,100 lambda=0,0.5 (defaults: encoder pointnet,pointnet2; "
                        "attention cross,self; T 30,100,500,1000; lambda 0,0.1,0.5,1.0)")
    p.add_argument("--preset", default=None,
                   help="grasp_multidex preset every configuration trains with (demo, h100, ...; default: none, "
                        "the full config). --quick uses demo")
    p.add_argument("--steps", type=int, default=None, help="training steps per configuration (default: the preset's)")
    p.add_argument("--train-time", type=float, default=None,
                   help="wall-clock limit per configuration's training (s; train.time_limit_s; a later run resumes)")
    p.add_argument("--dataset", default=None,
                   help="grasp dataset npz (data.dataset; default: the config's, --quick: assets/grasps_small)")
    p.add_argument("--base-encoder", default=None, choices=AXIS_VALUES["encoder"],
                   help="encoder of the base configuration (default: the preset's)")
    p.add_argument("--base-T", type=int, default=None, help="T of the base configuration (default: the preset's, 100)")
    p.add_argument("--opt-lambda", type=float, default=1.0,
                   help="lambda of the 'w/ opt.' rows of the encoder / attention / T tables (1.0: appendix D.3, and "
                        "the value Tables A1/A2 appear to use)")
    p.add_argument("--sim", choices=("mujoco", "mjx"), default="mujoco", help="physics backend of the grasp test")
    p.add_argument("--protocol", nargs="+", default=["scenediffuser"], choices=("scenediffuser", "strict"),
                   help="grasp-test protocol(s); the first is the one the tables show")
    p.add_argument("--per-object", type=int, default=64, help="grasps (random SO(3) rotations) per test object")
    p.add_argument("--objects", nargs="*", default=None, help="test objects (default: the unseen split)")
    p.add_argument("--n-objects", type=int, default=None, help="use only the first N test objects")
    p.add_argument("--max-rows", type=int, default=None, help="run only the first N rows of the grid")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (same rotations and noise for every row)")
    p.add_argument("--workers", type=int, default=None, help="processes for --sim mujoco (default: all cores)")
    p.add_argument("--runs", default=str(ROOT / "runs" / "grasp_ablation"),
                   help="where checkpoints are trained / reused (one folder per training configuration)")
    p.add_argument("--out", default=str(ROOT / "docs" / "results" / "grasp_ablation.json"), help="results JSON")
    p.add_argument("--merge", action="store_true",
                   help="keep the tables of an existing --out that this grid does not redo (a grid run in parts)")
    p.add_argument("--no-render", action="store_true", help="do not re-render docs/results_grasp.md")
    p.add_argument("--keep-per-object", action="store_true", help="keep the per-object breakdown in the JSON")
    p.add_argument("--quick", action="store_true",
                   help="CPU-sized: --preset demo with batch 16 and 256 points, --steps 200, assets/grasps_small, "
                        "3 objects x 4 grasps, mujoco (minutes on 2 cores; explicit options still win)")
    return p


def apply_quick(args, argv) -> None:
    """Fill unset options with the --quick (or the regular) defaults."""
    given = {a.split("=")[0] for a in argv if a.startswith("--")}
    if args.quick:
        if "--preset" not in given:
            args.preset = QUICK["preset"]
        if "--steps" not in given:
            args.steps = QUICK["steps"]
        if "--per-object" not in given:
            args.per_object = QUICK["per_object"]
        if "--n-objects" not in given and "--objects" not in given:
            args.n_objects = QUICK["n_objects"]
        if "--dataset" not in given:
            args.dataset = QUICK["dataset"]
    import experiments

    cfg = experiments.load_config("grasp_multidex", args.preset, {"data.dataset": args.dataset} if args.dataset else {})
    if args.dataset is None and not Path(cfg.data.dataset).exists() and (ROOT / QUICK["dataset"]).exists():
        print(f"note: {cfg.data.dataset} not found; training on {QUICK['dataset']} (pass --dataset to choose)")
        args.dataset = QUICK["dataset"]
    if args.base_encoder is None:
        args.base_encoder = cfg.model.encoder
    if args.base_T is None:
        args.base_T = cfg.diffusion.steps
    if args.steps is None:
        args.steps = cfg.train.steps


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    args = make_parser().parse_args(argv)
    try:
        parse_grid(args.grid)
        parse_values(args.values)
    except ValueError as e:
        sys.exit(f"grasp_ablation: {e}")
    apply_quick(args, argv)
    from sdjax import results

    rec = run(args)
    if args.merge and Path(args.out).exists():
        rec = merge_records(results.read_json(args.out), rec)
    results.write_json(args.out, rec)
    print_tables(rec)
    print(f"wrote {args.out} ({rec['wall_s']:.0f} s)")
    if not args.no_render:
        import render_grasp

        render_grasp.main()
    return rec


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
