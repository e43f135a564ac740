"""Franka arm planning results: the OMPL baseline on the test problems, and docs/results/arm_franka.json +
docs/results_arm.md from ``sdjax-eval --exp arm_franka`` records.

  python evals/arm_eval.py ompl --data runs/fk2plan_small --n-train-scenes 8 --out runs/arm_ompl.json
  python evals/arm_eval.py merge runs/arm_small/eval.json [--ompl runs/arm_ompl.json]   # -> docs/results + md
  python evals/arm_eval.py render                                                      # md from the json only

``merge`` keeps one record per (machine, sampler) under ``runs`` (a newer one replaces the older) and puts the
preferred run (h100/h200 before other GPUs before cpu; DDPM before DDIM) at the top level, so the file carries the
issue's keys (episodes, success, collision_rate, avg_steps, wall_s, machine, ompl, command, date) directly.
Nothing in the markdown is typed by hand: every number comes from the JSON.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from experiments.arm_franka import COLLISION_DEFAULTS  # noqa: E402
from sdjax import results  # noqa: E402

RESULTS = ROOT / "docs" / "results" / "arm_franka.json"
MARKDOWN = ROOT / "docs" / "results_arm.md"
PLAN_CLEARANCE = ROOT / "docs" / "results" / "arm_plan_clearance.json"
_PREFERENCE = {"h100": 0, "h200": 0, "a100": 1, "gpu": 2, "cpu": 3}
# Goals of issue 5 ("must show").
GOAL_SUCCESS, GOAL_COLLISION, GOAL_H100_S, GOAL_EPISODES = 0.90, 0.05, 60.0, 2560


def run_ompl(args) -> dict:
    """OMPL RRT-Connect on the unseen scenes' test problems (the ones ``sdjax-eval`` rolls out)."""
    from experiments import arm_franka
    from sdjax.data import fk2plan

    data = fk2plan.load_fk2plan(args.data)
    sids, q0, qg = arm_franka.test_cases(data, args.n_train_scenes, args.cases_per_scene, args.max_scenes)
    ok, plan_s = fk2plan.solve_problems([data.primitives[s] for s in sids], q0, qg, time_limit=args.time,
                                        workers=args.workers, seed=args.seed)
    rec = {
        "planner": "RRT-Connect (OMPL), no simplification", "cases": int(len(sids)), "scenes": len(set(sids)),
        "time_limit_s": args.time, "success": float(ok.mean()), "mean_plan_s": float(plan_s.mean()),
        "mean_plan_s_solved": float(plan_s[ok].mean()) if ok.any() else None,
        "success_per_case": ok.astype(int).tolist(),
    }
    return results.stamp(rec)


def merge(run: dict, ompl: dict | None, path: Path) -> dict:
    """Add one ``sdjax-eval`` record (optionally with a separate OMPL record) to the results file."""
    run = dict(run)
    if ompl is not None:
        o = {k: v for k, v in ompl.items() if k not in ("command", "date", "machine", "success_per_case")}
        o["command"] = ompl.get("command")
        n_o = len(ompl.get("success_per_case", [])) or ompl.get("cases")
        if n_o and run.get("episodes") and n_o > run["episodes"]:
            raise ValueError(f"OMPL record has {n_o} cases but the rollout {run.get('episodes')}: they must be the "
                             "same problems (or the first cases of each scene)")
        o["subset"] = bool(n_o and run.get("episodes") and n_o < run["episodes"])  # first cases of every scene
        run["ompl"] = o
    old = results.read_json(path, default={}) or {}
    key = lambda r: (r.get("machine"), r.get("sampler", "ddpm"), r.get("ddim_steps"),  # noqa: E731
                     r.get("planner", "diffusion"), r.get("guidance_inner") or 1, r.get("collision_scale") or 0.0, *(_col(r, k) for k in COLLISION_DEFAULTS), r.get("checkpoint"),
                     r.get("step"), (r.get("data") or {}).get("dir"),  # a later step of one run is another model
                     (r.get("compaction") or {}).get("segment", 0))  # same dynamics, another wall time
    runs = [r for r in old.get("runs", []) if key(r) != key(run)] + [run]
    # headline: the preferred machine, a run that meets issue 5's goals, DDPM, the original's goal-only guidance
    runs.sort(key=lambda r: (_PREFERENCE.get(r.get("machine"), 2), not meets_goals(r),
                             r.get("sampler", "ddpm") != "ddpm", (r.get("collision_scale") or 0.0) > 0))
    top = {k: v for k, v in runs[0].items()}
    top["runs"] = runs
    results.write_json(path, top)
    return top


def meets_goals(r: dict) -> bool:
    """Whether a run shows issue 5's must-show numbers: all 2560 episodes, success >= 90 %, collision rate < 5 %,
    wall time < 60 s (compilation apart)."""
    return bool((r.get("episodes") or 0) >= GOAL_EPISODES and (r.get("success") or 0.0) >= GOAL_SUCCESS
                and r.get("collision_rate", 1.0) < GOAL_COLLISION and (r.get("wall_s") or 1e9) < GOAL_H100_S)


def _model_label(r: dict) -> str:
    """``dir@step`` of a row's checkpoint (the last folder name), ``-`` for a planner without a model."""
    if r.get("planner", "diffusion") != "diffusion" or not r.get("checkpoint"):
        return "-"
    return f"`{Path(str(r['checkpoint'])).name}@{r.get('step')}`"


def _col(r: dict, name: str):
    """A run's collision-guide option ``name``, its default where the record has none (runs without the guide, or
    recorded before the option existed); 0 is a real t_max, so no ``or``."""
    v = r.get(name)
    return COLLISION_DEFAULTS[name] if v is None else v


def _guidance_label(r: dict) -> str:
    """'all_frame_exp x 0.2 + collision x 1.0 (margin 0.03 m, chord 8, ...)': a run's guides, as the tables say."""
    if r.get("planner") == "straight_line":
        return "none"
    guidance = f"{r.get('guidance')} x {r.get('guidance_scale')}"
    if (r.get("guidance_inner") or 1) > 1:
        guidance += f" (inner {r['guidance_inner']})"
    if r.get("collision_scale"):
        d = COLLISION_DEFAULTS
        extra = "".join([f", chord {r['collision_chord']}" if _col(r, "collision_chord") else "",
                         f", inner {r['collision_inner']}" if _col(r, "collision_inner") > 1 else "",
                         f", t <= {_col(r, 'collision_t_max')}" if _col(r, "collision_t_max") >= 0 else "",
                         f", frames 1-{r['collision_frames']}"
                         if _col(r, "collision_frames") != d["collision_frames"] else "",
                         f", clip {r['collision_clip']}" if _col(r, "collision_clip") != d["collision_clip"] else "",
                         ", relaxed margin" if _col(r, "collision_relax") else ""])
        guidance += f" + collision x {r['collision_scale']} (margin {r.get('collision_margin')} m{extra})"
    return guidance


def _trained_on(m: dict, d: dict) -> str:
    """'the first 8 scenes of `runs/fk2plan_small` (its file holds 160 trajectories)': a model's training data, from
    the record's ``model.trained_on`` (the checkpoint's own data config), else the evaluation data's split."""
    t = m.get("trained_on")
    if t:
        return (f"the first {t.get('train_scenes')} scenes of `{t.get('data_dir')}` (its file holds "
                f"{t.get('trajectories')} trajectories)")
    return f"{d.get('train_scenes')} training scenes (the file holds {d.get('trajectories')} trajectories)"


def _loop_label(r: dict) -> str:
    """'one program' or 'compacting: 25-step segments, batch 2560 -> 640 -> 160' (the sizes the first batch used)."""
    c = r.get("compaction")
    if not c:
        return "one program"
    sizes = (c.get("sizes_steps") or [[]])[0]
    return f"compacting: {c['segment']}-step segments" + (
        ", batch " + " -> ".join(str(b) for b, _ in sizes) if sizes else "")


def _fmt(v, spec=".3f"):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return format(v, spec) if isinstance(v, (int, float)) else str(v)


def plan_clearance_section(path: Path = PLAN_CLEARANCE) -> list[str]:
    """Markdown lines for ``evals/arm_plan_clearance.py``'s open-loop sweep (empty if the file is missing)."""
    pc = results.read_json(path)
    if not pc:
        return []
    lines = [
        "", "## Where the collisions come from (open-loop plans, `evals/arm_plan_clearance.py`)", "",
        f"One guided DDPM plan per test problem from its start state, no physics: {pc.get('cases')} problems of "
        f"{pc.get('scenes')} unseen scenes of `{pc.get('data')}`, checkpoint `{pc.get('checkpoint')}` step "
        f"{pc.get('step')} ({pc.get('machine')}, {pc.get('date')}). *Frames 1-16*: the plan frames the closed loop "
        "tracks (frame 10 is the PD target) come within 0 m of the scene; *chord*: the straight joint-space segment "
        "from the start to frame 10, the path the PD motion heads along; *last frame to goal*: L2 (rad).", "",
        "| setting | frames 1-16 in collision | chord in collision | either | median clearance (cm) | whole plan in "
        "collision | last frame to goal (rad) | plan s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in pc.get("rows", []):
        lines.append(
            f"| `{r['setting']}` | {100 * r['near_collided']:.1f} % | {100 * r['chord_collided']:.1f} % | "
            f"{100 * r['near_or_chord_collided']:.1f} % | {100 * r['near_clearance_median_m']:.1f} | "
            f"{100 * r['plan_collided']:.1f} % | {r['final_dist_mean_rad']:.2f} | {_fmt(r.get('plan_s'), '.1f')} |")
    lines += ["", f"Command: `{pc.get('command')}`. Settings: `goal` = A11 x 0.2; `colS` = collision guide x S; "
              "`chordK` = K chord points; `innerN` = N clipped guide steps per denoising step; `tmaxT` = the "
              "collision guide acts at t <= T only; `framesF` = it acts on plan frames 1..F (default 16); `clipC` = "
              "each guide step moves a normalised joint by at most C (default 0.1); `relax` = each arm sphere's margin "
              "drops to its clearance at the goal and the start. *Plan s*: the batch of all "
              f"problems on {pc.get('machine')}, compilation excluded (the guide's cost; n/a where not recorded)."]
    return lines


def render(rec: dict) -> str:
    """docs/results_arm.md from the results file."""
    runs = rec.get("runs", [rec])
    lines = [
        "# Franka arm planning (issue 5): results",
        "",
        "Generated by `python evals/arm_eval.py render` from `docs/results/arm_franka.json`; do not edit by hand.",
        "Each row is one `sdjax-eval --exp arm_franka --sim mjx` run: closed-loop MJX execution (PD kp = kd = 100,",
        "gravity off, 3 substeps of 1/60 s per planning step, frame 10 as target, success within 0.2 rad of the goal,",
        "failures count as max steps) in one world per test case, each in its own unseen scene; collisions with the",
        "scene are counted with the sphere model. OMPL RRT-Connect solves the same start/goal problems.",
        "",
    ]
    cpu = [r for r in runs if r.get("machine") == "cpu"]
    setup = lambda r: (r.get("checkpoint"), r.get("step"), (r.get("data") or {}).get("dir"))  # noqa: E731
    for ck, step, dd in dict.fromkeys(setup(r) for r in cpu):
        r0 = next(r for r in cpu if setup(r) == (ck, step, dd))
        m, d = r0.get("model", {}), r0.get("data", {})
        lines += [
            f"**CPU rows of `{ck}` on `{dd}` are a small subset with a small model**: a {m.get('encoder')} / d_model "
            f"{m.get('d_model')} model trained for {m.get('train_steps')} steps (batch {m.get('batch_size')}) on the "
            f"shared 2-core CPU on {_trained_on(m, d)}, evaluated on {r0.get('episodes')} cases of "
            f"{r0.get('scenes')} unseen scenes, not the 40 x 64 of the issue.",
            "",
        ]
    lines += [
        "| machine | model | episodes | scenes | success | collision rate | success w/o collision | avg steps | wall s "
        "| s / episode | loop | sampler | guidance | OMPL cases | OMPL success | OMPL mean plan s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        o = r.get("ompl", {}) or {}
        sampler = r.get("sampler", "ddpm")
        guidance = _guidance_label(r)
        sampler = (f"DDIM {r.get('ddim_steps')}" if sampler == "ddim" else "straight line, no model"
                   if sampler == "straight_line" else f"DDPM {r.get('diffusion_steps', 30)}")
        lines.append(
            f"| {r.get('machine')} | {_model_label(r)} | {r.get('episodes')} | {r.get('scenes')} | {_fmt(r.get('success'))} "
            f"| {_fmt(r.get('collision_rate'))} | {_fmt(r.get('success_collision_free'))} "
            f"| {_fmt(r.get('avg_steps'), '.1f')} | {_fmt(r.get('wall_s'), '.1f')} "
            f"| {_fmt(r.get('wall_s_per_episode'), '.3f')} | {_loop_label(r)} | {sampler} "
            f"| {guidance} | {o.get('cases', 'n/a')} | {_fmt(o.get('success'))} "
            f"| {_fmt(o.get('mean_plan_s'))} |"
        )
    lines += [
        "",
        "*Loop*: `one program` runs every planning step of a batch in one `lax.while_loop`, so all its episodes plan "
        "until the last one arrives (or 300 steps); `compacting` (`--compact-segment 25`, the default since "
        "2026-12-19) runs 25-step segments and gathers the episodes still running into a batch a quarter the size "
        "when they fit (`sdjax.sim.arm_rollout.rollout_compacting`). Per-episode dynamics are the same (a test checks "
        "it world by world against the one-program loop); only the sampler's random draws differ.",
        "",
        "Reproduce (CPU): `python -m sdjax.data.fk2plan --out runs/fk2plan_small --preset small`, "
        "`sdjax-train --exp arm_franka --preset small --out runs/arm_small_cos --train.time_limit_s 900`, then each "
        "run's `sdjax-eval` command below and `python evals/arm_eval.py merge <its --out json>`. GPU: one device call of "
        "`evals/device/arm_h100.sh` (data generation with the host's cores, training for a wall-clock budget, the "
        "OMPL baseline in parallel, then all 40 x 64 episodes; `CKPT=DIR` evaluates a carried checkpoint instead of "
        "training, `OMPL_CASES=k` gives OMPL the first k cases of each scene). The h100 rows: `CKPT=runs/arm_cpu GEN_S=60 "
        "OMPL_CASES=16 COL_SCALE=1.0 bash evals/device/arm_h100.sh`, where `runs/arm_cpu` holds step 1775 of "
        "`runs/arm_small_cos` (the CPU model above, trained on 8 scenes of the small preset), so on the device "
        "preset's 40 test scenes it meets scenes of a new dataset. The h200 row (the device tool served an H200 for "
        "that call): `python -m sdjax.data.fk2plan --out runs/fk2plan_small --preset small`, `sdjax-train --exp "
        "arm_franka --preset small --out runs/arm_small --train.time_limit_s 900` (2700 steps), step 2700 and "
        "`metrics.jsonl` copied into `runs/arm_cpu`, the test scenes made with `python -m sdjax.data.fk2plan --out "
        "runs/fk2plan_dev --preset device --test-only` (carried without `parts/`), then `GEN_S=0 CKPT=runs/arm_cpu "
        "PLAIN=0 COL_SCALE=1.0 OMPL_CASES=16 bash evals/device/arm_h100.sh` with carry `.whl`, `.whl_arm`, "
        "`runs/cache/panda`, `runs/arm_cpu`, `runs/fk2plan_dev` (`python evals/device/make_carry.py --arm "
        "--no-bundle`).",
    ]
    for r in runs:
        if r.get("machine") == "cpu":
            continue
        o = r.get("ompl", {}) or {}
        lines += ["", f"- {r.get('machine')} row{' (collision guide)' if r.get('collision_scale') else ''}: "
                      f"checkpoint `{r.get('checkpoint')}` step {r.get('step')}, {r.get('episodes')} episodes in "
                      f"{r.get('scenes')} unseen scenes, compile {_fmt(r.get('compile_s'), '.1f')} s apart from the "
                      f"wall time" + (f"; OMPL on the first {o.get('cases')} of these cases (the first cases of "
                                      "every scene)" if o.get("subset") else "") + f"; `{r.get('command')}`."]
    lines += [
        "",
        "Deviations from the original, each with a switch: the diffusion schedule (`schedule` below; the original's",
        "linear betas 1e-4..1e-2 at T = 30 end at abar_T = 0.859, so sampling from N(0, I) starts off the training",
        "distribution; `--diffusion.schedule linear` restores it), the predicted x0 clipped to +-`clip_x0` in",
        "normalised joints (`--clip-x0 0` is the original), collisions counted, one scene per world, no PhysX",
        "1 rad/s joint-velocity limit. Pipeline: `sdjax.robots.franka` (robosuite Panda, sphere collision model),",
        "`sdjax.data.tabletop` + `sdjax.data.fk2plan` (scenes, OMPL RRT-Connect trajectories, test problems),",
        "`experiments/arm_franka.py` (model, evaluation), `sdjax.sim.arm_rollout` (the jitted MJX loop).",
        "",
        "Scene-collision guidance (an sdjax addition, off by default; `--collision-scale`): a second guide on the",
        "first 16 plan frames ascends phi = -sum max(0, 0.03 m - clearance) over the arm's collision spheres, the",
        "clearance taken to the sample's own scene geoms by their exact signed distances",
        "(`sdjax.tasks.arm.objectives.collision_objective`). Rows with it say `+ collision x lambda`; `chord k`",
        "(`--collision-chord k`) adds k points of the straight joint-space segment from the current state to the PD",
        "target (frame 10), the path the PD motion heads along; `inner n` takes n clipped guide steps per denoising",
        "step (`--collision-inner`), `t <= k` guides the last denoising steps only (`--collision-t-max`), `clip c`",
        "bounds each guide step to +-c per normalised joint (`--collision-clip`, default 0.1), and `relaxed margin`",
        "(`--collision-relax`) lowers each sphere's margin to its clearance at the goal and the current state, so a",
        "goal beside an obstacle is not pushed away from.",
    ]
    lines += plan_clearance_section()
    lines += ["", "## Against the issue's goals", ""]
    for r in runs:
        label = "straight line" if r.get("planner") == "straight_line" else (
            f"DDIM {r.get('ddim_steps')}" if r.get("sampler") == "ddim" else f"DDPM {r.get('diffusion_steps', 30)}")
        ok_s = r.get("success", 0) >= GOAL_SUCCESS
        ok_c = r.get("collision_rate", 1) < GOAL_COLLISION
        subset = "" if r.get("episodes") == GOAL_EPISODES else f", {r.get('episodes')}-episode subset"
        subset += ", compacting loop" if r.get("compaction") else ""
        line = (f"- {r.get('machine')} ({label}, {_guidance_label(r)}{subset}): success {_fmt(r.get('success'))} "
                f"({'meets' if ok_s else 'below'} the {GOAL_SUCCESS:.0%} goal), collision rate "
                f"{_fmt(r.get('collision_rate'))} ({'meets' if ok_c else 'above'} the {GOAL_COLLISION:.0%} goal)")
        if r.get("machine") in ("h100", "h200"):
            full = r.get("episodes") == GOAL_EPISODES
            fast = r.get("wall_s", 1e9) < GOAL_H100_S
            line += (f"; {r.get('episodes')} episodes in {_fmt(r.get('wall_s'), '.1f')} s "
                     f"({'meets' if full and fast else 'misses'} all {GOAL_EPISODES} in < {GOAL_H100_S:.0f} s)")
        lines.append(line + ".")
    lines += ["", "## Runs", ""]
    for r in runs:
        m, d = r.get("model", {}), r.get("data", {})
        o = r.get("ompl", {}) or {}
        lines += [
            f"### {r.get('machine')}, {r.get('planner', 'diffusion')} / {r.get('sampler')}"
            f"{' + collision guide x ' + str(r['collision_scale']) if r.get('collision_scale') else ''} ({r.get('date')})",
            "",
            f"- command: `{r.get('command')}`",
            f"- checkpoint: `{r.get('checkpoint')}` at step {r.get('step')}; model: {m.get('encoder')} encoder, "
            f"d_model {m.get('d_model')}, {m.get('nblocks')} blocks, {m.get('n_points')} points, batch "
            f"{m.get('batch_size')}" + (f"; trained on {_trained_on(m, d)}" if m.get("trained_on") else ""),
            f"- data: `{d.get('dir')}`, {d.get('train_scenes')} training scenes, {d.get('trajectories')} trajectories "
            f"in the file; test problems: {d.get('test_problems')}",
            f"- diffusion: T = {r.get('diffusion_steps')}, {r.get('schedule', 'linear')} schedule, x0 clip "
            f"{r.get('clip_x0', 0)}; start-goal distance {_fmt(r.get('mean_start_dist_rad'))} rad on average, final "
            f"{_fmt(r.get('mean_final_dist_rad'))} rad",
            f"- rollout: {r.get('cases_per_scene')} cases per scene, max {r.get('max_steps')} steps, batch "
            f"{r.get('batch_size')}, compile {_fmt(r.get('compile_s'), '.1f')} s (excluded from wall s), mean "
            f"minimum clearance {_fmt(r.get('mean_min_clearance_m'), '.4f')} m"
            + (f"; {_loop_label(r)}, min batch {r['compaction'].get('min_batch')}, steps run at each size "
               f"{[n for _, n in r['compaction']['sizes_steps'][0]]}" if r.get("compaction") else ""),
        ]
        col = r.get("collisions")
        if col and col.get("collided"):
            lines.append(
                f"- collisions: {col['collided']} episodes; at the first contact the tracked plan frames themselves "
                f"penetrated the scene in {col['plan']} (the plan's fault) and were clear in {col['execution']} (the "
                f"PD motion cut into the scene); first contact at planning step {_fmt(col['first_step_median'], '.0f')}"
                f" (median), {col['in_first_step']} within the first step")
        if o:
            lines.append(
                f"- OMPL: {o.get('planner')}, {o.get('time_limit_s')} s limit per problem, {o.get('cases')} problems; "
                f"mean time of solved ones {_fmt(o.get('mean_plan_s_solved'))} s"
                + (f"; the diffusion planner's success on these same cases {_fmt(o['diffusion_success_same_cases'])}"
                   if "diffusion_success_same_cases" in o else "")
                + (f"; command `{o['command']}`" if o.get("command") else "")
            )
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    po = sub.add_parser("ompl", help="OMPL baseline on the test problems -> JSON")
    po.add_argument("--data", required=True)
    po.add_argument("--n-train-scenes", type=int, default=160)
    po.add_argument("--cases-per-scene", type=int, default=64)
    po.add_argument("--max-scenes", type=int, default=-1)
    po.add_argument("--time", type=float, default=2.0, help="RRT-Connect time limit per problem (s)")
    po.add_argument("--workers", type=int, default=1)
    po.add_argument("--seed", type=int, default=0)
    po.add_argument("--out", required=True)
    pm = sub.add_parser("merge", help="add an sdjax-eval record to the results file and regenerate the markdown")
    pm.add_argument("run")
    pm.add_argument("--ompl", default=None, help="a separate `ompl` record for the same problems")
    pm.add_argument("--results", default=str(RESULTS))
    pm.add_argument("--markdown", default=str(MARKDOWN))
    pr = sub.add_parser("render", help="regenerate the markdown from the results file")
    pr.add_argument("--results", default=str(RESULTS))
    pr.add_argument("--markdown", default=str(MARKDOWN))
    a = p.parse_args(argv)
    if a.cmd == "ompl":
        rec = run_ompl(a)
        results.write_json(a.out, rec)
        print(f"OMPL: {rec['cases']} problems, success {rec['success']:.3f}, mean {rec['mean_plan_s']:.3f} s; "
              f"wrote {a.out}")
        return
    if a.cmd == "merge":
        run = results.read_json(a.run)
        if run is None:
            sys.exit(f"arm_eval: {a.run} not found")
        ompl = results.read_json(a.ompl) if a.ompl else None
        rec = merge(run, ompl, Path(a.results))
    else:
        rec = results.read_json(a.results)
        if rec is None:
            sys.exit(f"arm_eval: {a.results} not found")
    Path(a.markdown).write_text(render(rec) + "\n")
    print(f"wrote {a.results} and {a.markdown}")


if __name__ == "__main__":
    main()
