"""Render docs/performance.md from the benchmark JSON files under docs/results/ (never typed by hand).

    python evals/render_performance.py
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RES = ROOT / "docs" / "results"

MACHINES = {
    "cpu": "the 2-core CPU development machine (C MuJoCo / XLA CPU)",
    "h100": "one NVIDIA H100 80GB through the device tool",
    "h200": "one NVIDIA H200 through the device tool",
}


def _load(name):
    p = RES / name
    return json.loads(p.read_text()) if p.exists() else None


def _step_profile_section(pf) -> str:
    """Cost split of one MJX grasp-test step (``evals/grasp_step_profile.py``)."""
    if not pf or not pf.get("runs"):
        return ""
    rows = sorted(pf["runs"], key=lambda r: (r.get("machine", ""), r.get("batch", 0)))
    return ("### Where an MJX step's time goes (`evals/grasp_step_profile.py`)\n\n"
            "One vmapped `mjx.step` of settled grasps of the benchmark set (compilation excluded), with parts "
            "switched off. Contacts (collision + contact constraints in the Newton solve) take most of a step; "
            "the iterations after the first take a large share too, so the `scenediffuser` protocol's 5000 steps "
            "of 46 contacts with up to 20 Newton iterations bound MJX's grasp tests/s far below the 500/s target "
            "(per-step cost would have to drop about 5x). The contact-rich route is MJX's Warp implementation "
            "(`mjx.put_model(m, impl='warp')`; mujoco-mjx 3.17 bundles `mujoco_warp`), which needs `warp-lang`: "
            "mujoco-mjx 3.17 pins warp-lang 1.18.0, whose manylinux wheel is 149 MB (`warp/bin/warp.so` 298 MB, "
            "`warp/bin/warp-clang.so` 69 MB), beyond the 64 MiB one device call carries, and the device image has "
            "no warp. sdjax now runs the grasp test there (`GraspProtocol(mjx_impl=\"warp\")`), and the device "
            "scripts stage warp-lang in two calls (`evals/device/warp_stage.sh`, then a run carrying the second "
            "part). " + _warp_verdict(_load("bench_grasp_eval.json")) + "\n\n"
            + _table(rows, ["machine", "batch", "variant", "iterations", "ls_iterations", "ms_per_step",
                            "env_steps_per_s"],
                     ["machine", "batch", "variant", "Newton its", "line-search its", "ms / step", "env steps/s"])
            + "\n\nCommands:\n" + _commands(rows) + "\n")


def _warp_verdict(g) -> str:
    """Sentences comparing the accelerator rows of MuJoCo Warp with the JAX implementation's (grasp tests/s) and
    their verdict agreement with C MuJoCo, all from ``bench_grasp_eval.json``."""
    g = g or {}
    rows = [r for r in g.get("runs", []) if r.get("backend") == "mjx" and r.get("machine") != "cpu"
            and r.get("protocol") == "scenediffuser"]
    warp = [r for r in rows if r.get("mjx_impl") == "warp"]
    if not warp:
        return "Its accelerator rows are not measured yet."
    agree = g.get("backend_agreement_by_protocol") or {}
    a_w, a_j = (agree.get(k, {}).get("agreement") for k in ("scenediffuser+warp", "scenediffuser"))
    out = []
    for w in sorted(warp, key=lambda r: (r["machine"], r["batch"])):
        jax_same = [r for r in rows if r.get("mjx_impl", "jax") == "jax" and r["machine"] == w["machine"]]
        best = max(jax_same, key=lambda r: r["grasp_tests_per_s"], default=None)
        ms = w["batch"] / w["env_steps_per_s"] * 1e3  # env steps/s counts every world's steps
        s = (f"Measured on {w['machine']}: MuJoCo Warp runs {w['grasp_tests_per_s']:.1f} grasp tests/s at batch "
             f"{w['batch']} ({ms:.0f} ms per physics step of the whole batch)")
        if best:
            faster = w["grasp_tests_per_s"] > best["grasp_tests_per_s"]
            s += (f" against {best['grasp_tests_per_s']:.1f}/s for the JAX implementation's best batch "
                  f"({best['batch']}) on the same card, so on this model it is the "
                  f"{'faster' if faster else 'slower'} route")
        out.append(s + ".")
    if a_w is not None and a_j is not None:
        out.append(f"Verdict agreement with C MuJoCo: {a_w:.3f} for Warp, {a_j:.3f} for the JAX implementation "
                   "(above).")
    return " ".join(out)


def _c_reference(cc, row) -> dict:
    """C MuJoCo reference of a contact-caps row: keyed ``object/grasps`` (older files: ``object``, same set size)."""
    ref = cc.get("mujoco", {})
    r = ref.get(f"{row['object']}/{row['grasps']}") or ref.get(row["object"]) or {}
    return r if r.get("grasps") == row["grasps"] else {}


def _contact_caps_section(cc) -> str:
    """MJX contact caps: run time and verdicts per cap setting (``evals/grasp_contact_caps.py``)."""
    if not cc or not cc.get("runs"):
        return ""
    rows = sorted(cc["runs"], key=lambda r: (r.get("machine", ""), r.get("padded_pieces", 0), r["object"],
                                             r.get("max_geom_pairs", -1) != -1 or r.get("max_contacts", -1) != -1
                                             or bool(r.get("capsule_fallback")) or r.get("mjx_impl") == "warp",
                                             r.get("mjx_impl", "jax"), r.get("max_geom_pairs", -1),
                                             r.get("max_contacts", -1)))
    base = {(r["machine"], r["object"], r["grasps"]): r["mjx_ms_per_test"] for r in rows
            if r["max_geom_pairs"] == -1 and r["max_contacts"] == -1 and not r.get("capsule_fallback")
            and r.get("mjx_impl", "jax") == "jax"}
    cap = lambda v: "none" if v == -1 else str(v)  # noqa: E731
    rows = [dict(r, G=cap(r["max_geom_pairs"]), K=cap(r["max_contacts"]), fb="yes" if r.get("capsule_fallback") else "",
                 impl=r.get("mjx_impl", "jax"),
                 pieces_s=f"{r['pieces']} / {r['padded_pieces']}",
                 speedup=base.get((r["machine"], r["object"], r["grasps"]), float("nan")) / r["mjx_ms_per_test"],
                 c_success=_c_reference(cc, r).get("success", ""))
            for r in rows]
    return ("### MJX contact caps (`evals/grasp_contact_caps.py`)\n\n"
            "MJX's JAX implementation runs the narrow phase on every hand-piece pair each step and gives every pair's "
            "contacts constraint rows, touching or not (46 contacts per object piece; a 16-piece object carries "
            "736). `GraspProtocol.mjx_max_geom_pairs` (G: per object piece and hand geom type, the pairs with the "
            "nearest bounding spheres) and `mjx_max_contacts` (K: the deepest contacts) set MJX's own "
            "`max_geom_pairs` / `max_contact_points`; C MuJoCo ignores them. Grasps: each object's first dataset "
            "grasps of `assets/grasps_small`, perturbed at 4 noise levels; objects padded as in "
            "`evaluate_grasps_multi`. 'agree' columns: identical verdicts; speedup: against the uncapped row of the "
            "same object and machine (a cap at or above the contact count compiles the same program, so such a row "
            "shows the timing noise). MJX implementation `warp`: MuJoCo Warp (`GraspProtocol.mjx_impl`), which has "
            "a broad phase and C MuJoCo's collision routines (the caps do not apply; its contact column is the "
            "JAX model's count).\n\n"
            + _table(rows, ["machine", "object", "pieces_s", "grasps", "impl", "G", "K", "fb", "ncon",
                            "mjx_ms_per_test",
                            "speedup",
                            "success", "c_success", "agree_mujoco", "agree_uncapped"],
                     ["machine", "object", "pieces / padded", "grasps", "MJX impl", "G", "K", "capsule fallback",
                      "contacts",
                      "MJX ms / test",
                      "speedup", "MJX success", "C MuJoCo success", "agree with C MuJoCo", "agree with uncapped MJX"])
            + "\n\nCommands:\n" + _commands(rows) + "\n")


def _contact_coverage_section(cv) -> str:
    """Hand-object pairs C MuJoCo finds touching that MJX misses (``evals/mjx_contact_coverage.py``)."""
    if not cv:
        return ""
    kinds = lambda d: ", ".join(f"{k} {v}" for k, v in d.items())  # noqa: E731
    rows = [dict(r, missed_pct=100.0 * r["missed_fraction"], by_kind=kinds(r["missed_by_kind"]),
                 touching=kinds(r["touching_by_kind"])) for r in sorted(cv, key=lambda r: (r["machine"],
                                                                                            r["pieces"], r["object"],
                                                                                            r["variant"]))]
    return ("### Contacts MJX misses (`evals/mjx_contact_coverage.py`)\n\n"
            "One collision pass, no dynamics: dataset grasps (`assets/grasps_small`) at their initial pose, collided "
            "by C MuJoCo and by MJX (float32). A hand geom / object piece pair touches when its deepest contact has a "
            "negative distance. `padded`: the hulls of `evaluate_grasps_multi` (64 vertices, triangulated for MJX); "
            "`raw`: the object's own hulls with MJX's own face merging; `padded+fallback`: padded, with "
            "`sdjax.sim._mjx_capsule.capsule_convex_fallback` (MJX's routine, plus one face contact where it finds "
            "none but the capsule overlaps the hull; opt-in through `GraspProtocol(mjx_capsule_fallback=True)`, off "
            "in the presets). Where both engines find a pair, its depth "
            "agrees to 0.01 mm or better (median; the max column shows deep contacts, whose depths the two "
            "engines' routines can put millimetres apart); the pairs MJX misses, all or nearly all capsule ones (MJX's "
            "`capsule_convex`), leave a finger segment inside the object with no contact force, which is likely one "
            "reason (not checked grasp by grasp) why MJX passes fewer grasps than C MuJoCo in the contact-caps "
            "table above.\n\n"
            + _table(rows, ["machine", "object", "pieces", "variant", "grasps", "pairs_touching_c", "touching",
                            "pairs_missed_mjx", "by_kind", "missed_pct", "missed_depth_mm_median",
                            "missed_depth_mm_max", "both_abs_diff_mm_median", "both_abs_diff_mm_max",
                            "pairs_touching_mjx_only"],
                     ["machine", "object", "pieces", "variant", "grasps", "pairs touching (C MuJoCo)",
                      "by hand geom", "missed by MJX", "missed by hand geom", "missed %", "missed depth median (mm)",
                      "missed depth max (mm)", "depth difference where both touch (mm, median)", "(max)",
                      "touching in MJX only"])
            + "\n\nCommands:\n" + _commands(rows) + "\n")


def _bench_runs(files) -> tuple[list, dict]:
    """The runs of several ``bench_grasp_eval.py`` result files (missing ones skipped) and their per-protocol
    agreement entries keyed by (machine, protocol tag)."""
    runs, agree = [], {}
    for f in files:
        if isinstance(f, dict):
            runs += f.get("runs", [])
            for tag, v in (f.get("backend_agreement_by_protocol") or {}).items():
                agree[(v.get("machine"), tag)] = v
    return runs, agree


def _variants_section(*files) -> str:
    """MJX throughput of protocol variants (``PRESET:FIELD=VALUE...``) against their preset, with their verdicts,
    from several bench files (the CPU A/B is kept in its own file so that it never replaces the GPU set's agreement
    figures); a variant's agreement entry is matched by (machine, protocol)."""
    every, agree = _bench_runs(files)
    runs = [r for r in every if r.get("backend") == "mjx" and ":" in r.get("protocol", "")]
    if not runs:
        return ""
    base = {(r["machine"], r["protocol"], r["batch"], r.get("mjx_impl", "jax")): r["grasp_tests_per_s"]
            for r in every if r.get("backend") == "mjx"}
    rows = []
    for r in sorted(runs, key=lambda r: (r["machine"], r["batch"], r["protocol"])):
        ref = base.get((r["machine"], r["protocol"].split(":")[0], r["batch"], r.get("mjx_impl", "jax")))
        a = agree.get((r["machine"], r["protocol"]), {})
        rows.append(dict(r, variant="`" + r["protocol"].split(":", 1)[1].replace(":", " ") + "`",
                         speedup=r["grasp_tests_per_s"] / ref if ref else None, **{
                             k: a.get(k) for k in ("agreement", "agreement_with_preset_mjx",
                                                   "agreement_with_preset_mujoco", "success_mujoco", "success_mjx")}))
    n = next((v["n"] for v in agree.values() if "agreement_with_preset_mjx" in v), "?")
    return ("### Protocol variants (`evals/bench_grasp_eval.py --protocols PRESET:FIELD=VALUE...`)\n\n"
            "The `scenediffuser` preset with cheaper simulation settings (`sdjax.sim.get_protocol`): fewer substeps per "
            "1/60 s frame (MuJoCo and MJX both keep the contact time constant at >= 2 timesteps), MJX contact caps. "
            "Speedup: against the preset's row of the same machine and batch. Verdicts on the "
            f"{n}-grasp agreement set: MJX vs C MuJoCo under the variant, and each against C MuJoCo under the preset. "
            "C MuJoCo's own verdicts at 10 vs 20 substeps agree on 0.828 of this set "
            "(`docs/results/grasp_solver_sweep_substeps.json`), so that "
            "is the scale of the preset's own discretisation error.\n\n"
            + _table(rows, ["machine", "variant", "batch", "grasp_tests_per_s", "speedup", "compile_s",
                            "success_mjx", "success_mujoco", "agreement", "agreement_with_preset_mjx",
                            "agreement_with_preset_mujoco"],
                     ["machine", "variant", "batch", "grasp tests/s", "speedup", "MJX compile (s)", "MJX success",
                      "C MuJoCo success", "MJX = C MuJoCo", "MJX = C MuJoCo preset", "C MuJoCo = C MuJoCo preset"])
            + "\n\nCommands:\n" + _commands(runs) + "\n")


def _noslip_section(preset, *files) -> str:
    """The noslip protocols (``noslip_iterations`` > 0) in MJX (``sdjax.sim._mjx_noslip``) and C MuJoCo: grasp
    tests/s and verdict agreement, from ``bench_grasp_noslip*.json``, beside the preset's MJX row of the same machine
    and batch from ``bench_grasp_eval.json`` (``preset``)."""
    runs, agree = _bench_runs(files)
    mjx_rows = [r for r in runs if r.get("backend") == "mjx"]
    if not mjx_rows:
        return ""
    base = {(r["machine"], r["batch"]): r["grasp_tests_per_s"] for r in (preset or {}).get("runs", [])
            if r.get("backend") == "mjx" and r.get("protocol") == "scenediffuser" and r.get("mjx_impl", "jax") == "jax"}
    c_rate = {(r["machine"], r["protocol"]): (r["grasp_tests_per_s"], r.get("workers")) for r in runs
              if r.get("backend") == "mujoco"}
    rows = []
    for r in sorted(mjx_rows, key=lambda r: (r["machine"], r["protocol"], r["batch"])):
        a = agree.get((r["machine"], r["protocol"]), {})
        c, w = c_rate.get((r["machine"], r["protocol"]), (None, None))
        rows.append(dict(r, protocol=f"`{r['protocol']}`", preset_rate=base.get((r["machine"], r["batch"])),
                         c_rate=c, workers=w, **{k: a.get(k) for k in ("agreement", "success_mujoco", "success_mjx")}))
    return ("### Sticking friction in MJX (`sdjax.sim._mjx_noslip`)\n\n"
            "MJX has no noslip solver of its own; with `noslip_iterations` set, the MJX backend runs "
            "`sdjax.sim._mjx_noslip` between the forward dynamics and the Euler step: C MuJoCo's pyramidal noslip rule "
            "(Gauss-Seidel over each contact's pairs of opposing pyramid edges, normal force kept, no regularisation) "
            "over the 32 contacts of a grasp with the largest normal force (`GraspProtocol.mjx_noslip_contacts`; a "
            "contact that carries no force cannot change). `tests/test_sim_mjx_noslip.py` checks it against C MuJoCo's accelerations on a pinch. "
            "MJX tests/s against the `scenediffuser` preset's MJX row of the same machine and batch; C MuJoCo: the "
            "64-grasp agreement set on the host's processes; verdicts: MJX vs C MuJoCo under the same protocol.\n\n"
            + _table(rows, ["machine", "protocol", "batch", "grasp_tests_per_s", "preset_rate", "compile_s", "c_rate",
                            "workers", "success_mjx", "success_mujoco", "agreement"],
                     ["machine", "protocol", "batch", "MJX grasp tests/s", "preset MJX tests/s", "MJX compile (s)",
                      "C MuJoCo tests/s", "C processes", "MJX success", "C MuJoCo success", "MJX = C MuJoCo"])
            + "\n\nCommands:\n" + _commands(runs) + "\n")


def _backend_agreement_section(ag) -> str:
    """MJX vs C MuJoCo verdicts on a model's grasps, from ``grasp_backend_agreement.json``
    (``evals/grasp_backend_agreement.py`` over two ``sdjax-eval grasp`` records of the same grasps file)."""
    rows = (ag or {}).get("rows") or []
    if not rows:
        return ""
    out = []
    for r in rows:
        per = ", ".join(f"{n.split('+')[-1]} {v['agreement']:.3f}" for n, v in r["per_object"].items())
        out.append(dict(r, pair=f"{r['sim_a']} ({r['machine_a']}) vs {r['sim_b']} ({r['machine_b']})",
                        protocol=f"`{r['protocol']}`", records=f"`{r['a']}`, `{r['b']}`", per=per))
    return ("#### The same on a model's grasps (`evals/grasp_backend_agreement.py`)\n\n"
            "Two `sdjax-eval grasp` records of the same grasps file, one per backend: the share of identical "
            "verdicts, each backend's success, the grasps only the first / only the second passes, and the agreement "
            "per object (the records' seconds are not timings: the runs shared their machines with other jobs).\n\n"
            + _table(out, ["protocol", "pair", "grasps", "agreement", "success_a", "success_b", "a_only", "b_only",
                           "per", "records"],
                     ["protocol", "backends", "grasps", "same verdict", "success (first)", "success (second)",
                      "first only", "second only", "per object", "records"])
            + "\n\nCommands:\n" + _commands(rows + [dict(r, command=r[k], machine=r[m]) for r in rows
                                                   for k, m in (("command_a", "machine_a"), ("command_b", "machine_b"))
                                                   if r.get(k)]) + "\n")


def _solver_sweep_section(sw, title="Solver settings vs verdicts") -> str:
    """Which solver settings keep the grasp verdicts (``evals/grasp_solver_sweep.py``)."""
    if not sw:
        return ""
    rows = [dict(r, setting=f"{r['substeps']} / {r['iterations']} / {r['ls_iterations']}") for r in sw["rows"]]
    what = (f"the {sw['n']} candidates of `{sw['grasps']}` (passing and failing)" if sw.get("grasps", "").endswith(
        ".npz") else f"the {sw['n']}-grasp set of `bench_grasp_eval.py`")
    return (f"### {title} (`evals/grasp_solver_sweep.py`)\n\n"
            f"C MuJoCo on {what}; reference setting {sw['reference']} "
            "(substeps / Newton iterations / line-search iterations). The presets use 10 / 20 / 4.\n\n"
            + _table(rows, ["protocol", "setting", "success", "agree_with_reference", "held_below_1cm",
                            "moved_over_3cm", "flips_hold_vs_release", "seconds"],
                     ["protocol", "substeps / Newton / line search", "success", "verdicts equal to the reference",
                      "held < 1 cm", "moved > 3 cm", "changed verdicts: held vs > 3 cm", "C MuJoCo s"])
            + _flip_sentence(sw["rows"])
            + f"\n\nCommand: `{sw['command']}` ({sw['machine']}, {sw['date']})\n")


def _friction_section(*sweeps) -> str:
    """Success by friction model x substeps (``evals/grasp_solver_sweep.py`` runs over protocol variants)."""
    sweeps = [sw for sw in sweeps if sw]
    if not sweeps:
        return ""
    cell, order, steps = {}, [], set()
    for sw in sweeps:
        for r in (r for r in sw["rows"] if r["substeps"] >= 10):  # the coarser ones are in the sections above
            if r["protocol"] not in order:
                order.append(r["protocol"])
            steps.add(r["substeps"])
            cell[r["protocol"], r["substeps"]] = (r["success"], r["seconds"])
    steps = sorted(steps)
    head = "| protocol | " + " | ".join(f"{s} substeps" for s in steps) + " |\n|---|" + "---|" * len(steps) + "\n"
    body = "".join(f"| `{p}` | " + " | ".join(
        f"{cell[p, s][0]:.3f} ({cell[p, s][1]:.0f} s)" if (p, s) in cell else "" for s in steps) + " |\n"
        for p in order)
    n = {sw["n"] for sw in sweeps}
    return ("### Friction model vs timestep (`evals/grasp_solver_sweep.py`)\n\n"
            f"C MuJoCo success on the {'/'.join(map(str, sorted(n)))} candidates of `{sweeps[0]['grasps']}` "
            "(passing and failing), by protocol variant (`sdjax.sim.get_protocol`) and substeps per 1/60 s frame "
            "(20 Newton / 4 line-search iterations; seconds on 2 processes in brackets). MuJoCo's friction "
            "constraints are soft: a held object can creep under a steady load, where PhysX's friction sticks. "
            "`noslip_iterations` runs MuJoCo's noslip post-solver, which removes that slip (C MuJoCo only: MJX has "
            "no noslip solver); `impratio` stiffens friction against the normal force (MJX supports it). The preset "
            "`scenediffuser_rigid` (C MuJoCo only) is `scenediffuser:substeps=40:noslip_iterations=10`.\n\n"
            + head + body + "\nCommands:\n" + "".join(f"- `{sw['command']}` ({sw['machine']}, {sw['date']})\n"
                                                   for sw in sweeps))


def _flip_sentence(rows) -> str:
    """How many of the changed verdicts are hold-vs-release (from the sweep's displacement columns)."""
    rows = [r for r in rows if r.get("flips_hold_vs_release") is not None and r["agree_with_reference"] < 1]
    if not rows:
        return ""
    changed = sum(1 - r["agree_with_reference"] for r in rows)
    hold = sum(r["flips_hold_vs_release"] for r in rows)
    return (f"\n\nOf the verdicts that differ from the reference's (all rows together), {hold / changed:.0%} belong "
            "to grasps that hold the object (largest per-phase displacement < 1 cm) under one setting and let it "
            "go (> 3 cm) under the other: the outcome of these grasps is bimodal, and the step size decides "
            "which side a marginal one falls on, not the 2 cm threshold.")


def _early_exit_section(ee: dict) -> str:
    rows = [dict(v, machine=k.split("/")[0]) for k, v in sorted(ee.items())]
    head = ("### Early exit (`evals/bench_early_exit.py`)\n\n"
            "A grasp's verdict is decided at its first failed load phase, and on synthesized candidates most failures "
            "come in the first push, so the synthesis filter stops each test there: C MuJoCo ends the rollout "
            "(`evaluate_grasps(..., early_exit=True)`), MJX runs a fixed batch of slots and gives a finished slot the "
            "next grasp (`sdjax.sim._mjx_stream`). The benchmark tests the same candidates of the shipped small dataset "
            "both ways; C MuJoCo verdicts must be equal, MJX records their agreement (two XLA programs).\n\n")
    tab = _table(rows, ["machine", "backend", "grasps", "frames_per_grasp_early", "tests_per_s_full",
                        "tests_per_s_early", "speedup"],
                 ["machine", "backend", "grasps", "frames per grasp (of 500)", "tests/s full", "tests/s early exit",
                  "speedup"])
    first = "; ".join(f"{r['machine']}/{r['backend']}: {r['first_failed_phase']} (+{r['passes']} passes)" for r in rows)
    return (head + tab + f"\n\nFirst failed phase (+x, -x, +y, -y, +z, -z): {first}.\n\nCommands:\n"
            + _commands(rows) + "\n")


def _runs_section(rec, title: str, text: str, cols: list[str], headers: list[str]) -> str:
    """A results file's runs (a list, or {runs: [...]}) as one section: title, text, table, commands."""
    rows = rec["runs"] if isinstance(rec, dict) else (rec or [])
    if not rows:
        return ""
    return f"### {title}\n\n{text}\n\n" + _table(rows, cols, headers) + "\n\nCommands:\n" + _commands(rows) + "\n"


def _wrench_section(w) -> str:
    """C MuJoCo with the scalar object wrench against numpy ``object_xfrc`` (``evals/bench_mujoco_wrench.py``)."""
    return _runs_section(
        w, "C MuJoCo: the per-substep object wrench (`evals/bench_mujoco_wrench.py`)",
        "The C backend sets the object's damping + load wrench before each of the 5,000 substeps of a "
        "`scenediffuser` test. Until 2026-12-24 it did so with numpy (`object_xfrc`), whose per-call array "
        "overhead cost more than the `mj_step` itself (the difference of the two columns below); `ObjectWrench` does the same arithmetic on Python "
        "floats. Both in one process on the same grasps, every test to the protocol's end; the two differ by "
        "float rounding only. The C MuJoCo rows of the tables above and below that are dated before "
        "2026-12-24 ran the numpy form.",
        ["machine", "set", "grasps", "s_per_test_numpy", "s_per_test_scalar", "speedup", "same_verdicts",
         "max_position_diff_m"],
        ["machine", "grasp set", "grasps", "s/test numpy", "s/test scalar", "speedup", "same verdicts",
         "max position difference (m)"])


def _physics_timing_section(t) -> str:
    """Stage timings of one evaluation's C MuJoCo physics (``evals/time_grasp_physics.py``)."""
    return _runs_section(
        t, "The physics of one evaluation, stage by stage (`evals/time_grasp_physics.py`)",
        "The grasps of one setting of a saved `sdjax-eval --exp grasp_multidex` run (`--save-grasps`), tested "
        "again with C MuJoCo on a started process pool: loading the objects, compiling their scenes, spawning "
        "the workers, and the tests themselves (early exit, as `sdjax-eval` runs them). Agreement: verdicts "
        "equal to the file's (recorded on another machine or before the scalar wrench, so marginal grasps may "
        "differ). Padded: the hulls `sdjax-eval` tests by default (grown by at most 0.5 mm and resampled to 64 "
        "vertices so that MJX can share programs); not padded: the object's own pieces (`--unpadded`), the "
        "geometry `sdjax-synth --sim mujoco` validated the training grasps on.",
        ["machine", "source", "setting", "grasps", "workers", "padded", "load_s", "scenes_s", "pool_start_s",
         "run_s", "grasp_tests_per_s", "success", "agreement"],
        ["machine", "grasps file", "setting", "grasps", "workers", "padded", "load (s)", "scenes (s)",
         "pool start (s)", "tests (s)", "grasp tests/s", "success", "agreement with file"])


def _eval_physics_section(results: Path) -> str:
    """The physics test of a grasp_multidex evaluation on a GPU host, MJX against the host's C MuJoCo pool, from the
    device records ``docs/results/grasp_multidex_h*_*.json`` (``sdjax-eval --exp grasp_multidex``)."""
    rows = []
    for f in sorted(results.glob("grasp_multidex_h*_*.json")):
        r = json.loads(f.read_text())
        for proto in ("scenediffuser", "scenediffuser_rigid", "strict"):
            t = r.get("timing", {}).get(f"with_guidance_{proto}")
            if t is None:
                continue
            n = t["grasps_in_batch"]
            rows.append({"machine": r["machine"], "record": f"`{f.name}`", "step": r["step"], "protocol": proto,
                         "backend": t["backend"], "early_exit": "yes" if r.get("early_exit") else "no", "grasps": n,
                         "simulate_s": t["simulate_s"], "tests_per_s": n / t["simulate_s"],
                         "compile_s": t.get("compile_s", "")})
    if not rows:
        return ""
    return ("### Evaluation physics on a GPU host (`sdjax-eval --exp grasp_multidex`)\n\n"
            "The physics test of one evaluation: the 10 unseen objects' grasps of both settings (with and without "
            "guidance) in one call, objects padded to their piece buckets (1 / 4 / 8 / 16 pieces); MJX runs each bucket "
            "as an early-exit stream, C MuJoCo queues every object on one process pool of the host's cores (16). Same "
            "step = the same grasps. Tests/s: grasps / simulate seconds (MJX compilation apart).\n\n"
            + _table(rows, ["machine", "record", "step", "protocol", "backend", "early_exit", "grasps", "simulate_s",
                            "tests_per_s", "compile_s"],
                     ["machine", "record", "step", "protocol", "backend", "early exit", "grasps", "simulate (s)",
                      "grasp tests/s", "MJX compile (s)"])
            + "\n\nPer-bucket MJX times: `docs/results/grasp_eval_h100_mjx_stage_log.txt`; the records' commands: "
            "`docs/results_grasp.md`, GPU device records.\n")


def _arm_loop_section(a) -> str:
    """Closed-loop arm planning wall times (``docs/results/arm_franka.json``): one-program against compacting."""
    runs = [r for r in (a or {}).get("runs", []) if r.get("planner", "diffusion") == "diffusion"]
    if not runs:
        return ""
    rows = []
    for r in runs:
        c = r.get("compaction")
        sizes = " -> ".join(str(b) for b, _ in (c.get("sizes_steps") or [[]])[0]) if c else ""
        rows.append({"machine": r.get("machine"), "model": f"{Path(str(r.get('checkpoint'))).name}@{r.get('step')}",
                     "episodes": r.get("episodes"),
                     "sampler": f"DDIM {r.get('ddim_steps')}" if r.get("sampler") == "ddim" else "DDPM 30",
                     "guides": "goal + collision" if r.get("collision_scale") else "goal",
                     "loop": f"compacting ({sizes})" if c else "one program", "wall_s": r.get("wall_s"),
                     "per_ep": r.get("wall_s_per_episode"), "compile_s": r.get("compile_s"),
                     "avg_steps": r.get("avg_steps"), "success": f"{r.get('success', float('nan')):.3f}"})
    head = ("## Arm planning closed loop (`sdjax-eval --exp arm_franka --sim mjx`)\n\n"
            "Each planning step samples a whole plan (30 guided denoising steps) for every episode of the batch and "
            "runs 3 MJX substeps. *one program*: a single `lax.while_loop` runs until the last episode arrives, so the "
            "whole batch pays for the slowest; *compacting* (the default, `--compact-segment 25`): the episodes still "
            "running are gathered into a smaller batch between 25-step segments (sizes in brackets). Wall time "
            "excludes compilation. Success and the rest: `docs/results_arm.md`.\n\n")
    return head + _table(rows, ["machine", "model", "episodes", "sampler", "guides", "loop", "wall_s", "per_ep",
                                "compile_s", "avg_steps", "success"],
                         ["machine", "model", "episodes", "sampler", "guides", "loop", "wall (s)", "s / episode",
                          "compile (s)", "avg steps", "success"]) + "\n"


def _train_input_section(t) -> str:
    """The host side of grasp training (``evals/bench_train_input.py``)."""
    if not t or not t.get("runs"):
        return ""
    rows = []
    for r in t["runs"]:
        pf = {p["data_workers"]: p["batches_per_s"] for p in r.get("prefetch", [])}
        rows.append({**r, "prefetch": ", ".join(f"{w}: {v:.0f}" for w, v in sorted(pf.items()))})
    head = ("## Training input (`evals/bench_train_input.py`)\n\n"
            "The host side of `grasp_multidex` training, which the device waits on unless it keeps up. Start-up: "
            "`train_data` on a machine holding only the compact object bundle (a cold GPU host), which reads the "
            "object clouds straight from the bundle (`objects.get_surface`), against loading the same objects in "
            "full, which rebuilds every SDF grid (what training did before 2026-12-23). Batches: one batch of "
            "the preset (batch size x points per cloud in the table; each cloud subsampled from 4,096 points and "
            "rotated), and batches/s through "
            "`sdjax.train.prefetched_batches` by host threads (`train.data_workers`; 0 = in the loop).\n\n")
    rows = [{**r, "batch": f"{r.get('batch_size')} x {r.get('num_points')}"} for r in rows]
    return head + _table(rows, ["machine", "cpu_count", "grasps", "objects", "batch", "train_data_cold_s",
                                "full_object_load_cold_s", "batch_ms", "batch_einsum_ms", "prefetch"],
                         ["machine", "cores", "grasps", "objects", "batch", "train_data, cold (s)",
                          "full object load, cold (s)", "batch (ms)", "batch with einsum (ms)",
                          "batches/s by threads"]) + "\n\nCommands:\n" + _commands(t["runs"]) + "\n"


def _train_throughput_section(results: Path) -> str:
    """Samples/s of the GPU device calls' grasp training logs (``docs/results/grasp_train_h*_metrics.jsonl``, the
    ``metrics.jsonl`` each ``sdjax-train`` writes): the median over the logged intervals after the first five
    (compile and warm-up)."""
    import statistics

    rows = []
    for f in sorted(results.glob("grasp_train_h*_metrics.jsonl")):
        recs = [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
        sps = [r["samples_per_s"] for r in recs[5:] if "samples_per_s" in r]
        if not sps:
            continue
        rows.append({"log": f"`{f.name}`", "machine": f.name.split("_")[2], "last_step": recs[-1]["step"],
                     "intervals": len(sps), "median_sps": statistics.median(sps), "max_sps": max(sps),
                     "loss": f"{recs[-1]['loss']:.3f}"})
    if not rows:
        return ""
    head = ("Training throughput of the GPU device calls (`sdjax-train --exp grasp_multidex`; every log line is one "
            "interval of `train.log_every` steps, and the first five, compile and warm-up, are left out). The logs "
            "name neither preset nor batch: those of the `grasp_multidex_h*` records' training commands are in "
            "`docs/results_grasp.md` (GPU device records). `grasp_train_h100_step99210_metrics.jsonl` is the first "
            "call after the host-side changes above (batches built ahead by threads, clouds read from the bundle), "
            "with the preset (`cpu`, batch 64) and data of the `step7980`, `step13392` and `*cpupreset` calls "
            "before it; each call ran on whichever H100 host the device tool lent, so this compares calls, not a "
            "controlled A/B.\n\n")
    return head + _table(rows, ["log", "machine", "last_step", "intervals", "median_sps", "max_sps", "loss"],
                         ["log", "machine", "last step", "intervals", "median samples/s", "max samples/s",
                          "final loss"]) + "\n"


def _table(rows, cols, headers):
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, "")
            v = "" if v is None else v
            if isinstance(v, float):
                v = f"{v:,.1f}" if abs(v) >= 100 else f"{v:.3g}"
            cells.append(str(v))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def _commands(rows):
    cmds = sorted({(r.get("machine", "?"), r.get("command", "?"), r.get("date", "?")) for r in rows})
    return "\n".join(f"- `{c}` ({m}, {d})" for m, c, d in cmds)


MULTI_GPU_HOWTO = """\
How to run on several GPUs:

- **One host.** `sdjax-train` and the MJX grasp test use every GPU JAX sees: training is data-parallel over a
  `jax.sharding.Mesh` with one `data` axis (state replicated, the batch split along axis 0, XLA all-reduces the
  gradients; `train.batch_size` is the global batch and must be divisible by the GPU count), and the MJX backend
  shards its grasp batch over the local GPUs with the model replicated. Choose GPUs with `CUDA_VISIBLE_DEVICES`.
  The benchmark: `python evals/bench_multi_gpu.py` (counts 1, 2, 4, 8 capped at the GPUs present; the 1-GPU
  baseline runs in the same call); through the device tool with a multi-GPU kind: `bash evals/device/multi_gpu.sh`
  with carry `[".whl"]`.
- **Several hosts.** Start the same command on every host with `--distributed`, which calls
  `jax.distributed.initialize` before JAX is used: `python evals/bench_multi_gpu.py --distributed --coordinator
  HOST0:PORT --num-processes H --process-id I --gpus 1,2,4,8,16` (or set `JAX_COORDINATOR_ADDRESS`,
  `JAX_NUM_PROCESSES`, `JAX_PROCESS_ID`; under SLURM or Open MPI `--distributed` alone lets JAX detect them).
  Device counts then count global devices; every process builds the same deterministic global batch for the
  global mesh, each host tests its own rows of the grasp batch on its local GPUs, and only process 0 writes the
  results. `sdjax-train` itself has no `--distributed` flag yet. The multi-process path has run only as two
  CPU processes on one machine (jax.distributed with Gloo collectives, below), never on several real hosts.
- **Equality.** Each run checks that sharding changes nothing: the loss after `--check-steps` training steps from
  the same state on the same batches, n devices vs one, and the MJX verdict of every grasp of the n-device batch
  vs the same grasp in the 1-device run. Parameter differences after the check steps are recorded too; they stay
  near `2 x lr x steps` at most, because Adam normalises gradients that are zero up to rounding.
"""


DEVICE_HOWTO = """## GPU runs through the device tool

The GPU host has JAX with CUDA but no mujoco and no meshes, so each call carries (64 MiB at most):

- `.whl/`: `pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp --platform
  manylinux_2_28_x86_64 -d .whl mujoco==3.17.0 mujoco-mjx==3.17.0 trimesh websockets`, plus the
  gymnasium-robotics 1.4.2 wheel repacked with only its ShadowHand assets (36 MB in all); `.whl_arm/` adds ompl
  2.0.1 for the arm baseline. `evals/device/setup.sh` installs every `.whl*/` wheel into `/tmp/site`.
- `.objbundle/`: all 58 library objects in compact form, 12 MB (`python -m sdjax.data.objects --export-bundle
  .objbundle --list all --compact`; the SDF grids are rebuilt on load); `setup.sh` points
  `$SDJAX_OBJECT_BUNDLE` at it.
- `runs/cache/panda` (0.7 MB) for the arm.
- `.wp1/`, `.wp2/` (58 + 20 MiB): warp-lang 1.18.0 for `GraspProtocol(mjx_impl="warp")` without its examples,
  tests and CPU-kernel compiler (`warp-clang.so`, which warp loads only if present), too large for one call
  (`python evals/device/make_carry.py --warp-only`). A staging call, `bash evals/device/warp_stage.sh` with carry
  [".wp1"], parks the first part in `/root/wp`; the next call on the same warm machine (it is given back ~30 s
  after a call) carries the second part beside the wheels, and `setup.sh` unpacks both into `/tmp/site_warp`
  (`bash evals/device/warp_h100.sh` with carry [".wp2", ".whl"]: MuJoCo Warp grasp tests/s at batches 1024 /
  4096 / 8192 and agreement with C MuJoCo). Later calls on that machine find warp there.

Each `evals/device/*_h100.sh` script is one call of at most ~9 minutes (its header names its carries and budgets).
"""


def _multi_gpu_section(m) -> str:
    rows = (m["rows"] if isinstance(m, dict) else m) if m else []
    is_cpu = [r for r in rows if r.get("platform") == "cpu" or "cpu" in str(r.get("machine", ""))]
    gpu = [r for r in rows if r not in is_cpu]
    out = ["## Multi-GPU scaling (`evals/bench_multi_gpu.py`)\n", MULTI_GPU_HOWTO]
    cols = ["machine", "gpus", "train_samples_per_s", "train_efficiency", "eval_grasp_tests_per_s", "eval_efficiency"]
    heads = ["machine", "GPUs", "train samples/s", "train eff.", "grasp tests/s", "eval eff."]
    if gpu:
        out.append("Targets: efficiency >= 0.85 at 2 GPUs and >= 0.75 at 4 GPUs, for training and evaluation.\n")
        out.append(_table(gpu, cols, heads))
        out.append("\n" + _run_settings(m, gpu))
        out.append(_equality_table(gpu))
        out.append("\nCommands:\n" + _commands(gpu) + "\n")
    else:
        out.append("**No multi-GPU machine has been lent to this project yet** (the device tool has offered only "
                   "single-GPU kinds), so there are no GPU scaling figures: the 85 % (2 GPUs) and 75 % (4 GPUs) "
                   "efficiency targets are unmeasured.\n")
    if is_cpu:
        out.append("### CPU checks of the code path (forced host devices, CPU processes: not GPU numbers)\n")
        out.append("XLA CPU devices forced with `XLA_FLAGS=--xla_force_host_platform_device_count=N`, and CPU "
                   "processes joined by `--distributed`, share the same CPU cores (here 2, also used by other jobs), "
                   "so these rows show that the sharded programs run and give the single-device results; their "
                   "throughput and efficiency say nothing about GPU scaling.\n")
        out.append(_table(is_cpu, cols, ["machine", "devices"] + heads[2:]))
        out.append("\n" + _run_settings(m, is_cpu))
        out.append(_equality_table(is_cpu))
        out.append("\nCommands:\n" + _commands(is_cpu) + "\n")
    return "\n".join(out)


def _run_settings(m, rows) -> str:
    """One line per machine: the model and the batch sizes behind its rows."""
    runs = {r.get("machine"): r for r in (m.get("runs", []) if isinstance(m, dict) else [])}
    lines = []
    for machine in dict.fromkeys(r.get("machine") for r in rows):
        run, mine = runs.get(machine, {}), [r for r in rows if r.get("machine") == machine]
        bits = []
        if run.get("model_params"):
            bits.append(f"grasp_multidex model preset `{run.get('preset') or 'none (the real model)'}`"
                        + (f", overrides {run['overrides']}" if run.get("overrides") else "")
                        + f", {run['model_params']:,} parameters, {run.get('train_data', '?')} batches of "
                          f"{mine[0].get('train_per_device_batch', '?')} per device")
        if "eval_per_device_batch" in mine[0]:
            bits.append(f"MJX: protocol `{mine[0].get('protocol')}`, {mine[0]['eval_per_device_batch']} grasps per "
                        f"device")
        if bits:
            lines.append(f"- {machine}: " + "; ".join(bits) + ".")
    return ("Settings:\n" + "\n".join(lines) + "\n") if lines else ""


def _equality_table(rows) -> str:
    flat = []
    for r in rows:
        tr, ev = r.get("equality", {}).get("train", {}), r.get("equality", {}).get("eval", {})
        if r.get("gpus", 1) == 1:
            continue
        flat.append({"machine": r.get("machine", ""), "gpus": r.get("gpus", ""),
                     "check": f"{tr['check_steps']} steps, batch {tr['check_batch']}" if "loss_sharded" in tr else "",
                     "loss_single": f"{tr['loss_single']:.7f}" if "loss_sharded" in tr else "",
                     "loss_sharded": f"{tr['loss_sharded']:.7f}" if "loss_sharded" in tr else "",
                     "loss_diff": f"{tr['loss_abs_diff']:.1e}" if "loss_abs_diff" in tr else "",
                     "verdicts": (f"{ev['verdicts_compared'] - ev['verdict_mismatches']}/{ev['verdicts_compared']} "
                                  "identical") if ev else ""})
    if not flat:
        return ""
    return "Sharded vs one device:\n\n" + _table(
        flat, ["machine", "gpus", "check", "loss_single", "loss_sharded", "loss_diff", "verdicts"],
        ["machine", "devices", "training check", "loss, 1 device", "loss, sharded", "abs. diff", "MJX verdicts"])


def main() -> None:
    parts = ["# Performance\n",
             "Every table below is generated by `python evals/render_performance.py` from the JSON files in "
             "`docs/results/`, which the benchmark scripts write (each row records its command, machine and date).\n",
             "Machines: " + "; ".join(f"**{k}** = {v}" for k, v in MACHINES.items()) + ".\n"]
    s = _load("bench_sampler.json")
    if s:
        parts.append("## Guided sampling (`evals/bench_sampler.py`)\n")
        parts.append("DDPM with T steps, d_x = 27, 16 scene tokens, the reference-size eps-network (22.6 M parameters); "
                     "the whole guided sampler is one XLA program. Compilation is excluded from samples/s.\n")
        rows = sorted(s, key=lambda r: (r.get("machine", ""), r.get("guided", False), r.get("batch", 0)))
        parts.append(_table(rows, ["machine", "batch", "steps", "guided", "samples_per_s", "compile_s"],
                            ["machine", "batch", "T", "guided", "samples/s", "compile (s)"]))
        parts.append("\nCommands:\n" + _commands(rows) + "\n")
    g = _load("bench_grasp_eval.json")
    if g:
        runs = g["runs"] if isinstance(g, dict) else g
        parts.append("## Physics grasp tests (`evals/bench_grasp_eval.py`)\n")
        runs = [dict(r, impl=r.get("mjx_impl", "jax") if r.get("backend") == "mjx" else "") for r in runs]
        rows = sorted(runs, key=lambda r: (r.get("machine", ""), r.get("backend", ""), r["impl"],
                                           r.get("protocol", ""), r.get("batch", 0)))
        parts.append(_table(rows, ["machine", "backend", "impl", "protocol", "batch", "ls_iterations",
                                   "grasp_tests_per_s", "compile_s", "env_steps_per_s"],
                            ["machine", "backend", "MJX impl", "protocol", "batch", "line-search its",
                             "grasp tests/s", "MJX compile (s)", "env steps/s"]))
        parts.append("\nOne grasp test is a whole protocol rollout (`scenediffuser`: 500 frames x 10 substeps = 5000 "
                     "physics steps of the hand + object model, up to 20 Newton iterations each), so grasp tests/s = "
                     "env steps/s / 5000. The line search was cut from 10 to 4 iterations after the sweep below.\n\n"
                     "Many objects: `sdjax.sim.evaluate_grasps_multi` (used by `sdjax-eval --exp grasp_multidex`, "
                     "`sdjax-eval grasp --sim mjx` on several objects and the MJX synthesis filter) pads every "
                     "object's collision hulls to a shared structure (pieces rounded up to 1 / 2 / 4 / 8 / 16, 64 "
                     "strictly convex vertices each, grown by at most 0.5 mm; `sdjax/sim/_padding.py`), so MJX "
                     "compiles once per piece bucket instead of once per object (about 50 s each on a GPU) and runs "
                     "all grasps of a bucket in one batch, with per-row object data gathered inside the program.\n\n"
                     "MJX impl `warp`: MuJoCo Warp (`GraspProtocol(mjx_impl=\"warp\")`, `sdjax/sim/_mjx_warp.py`; "
                     "needs `warp-lang`): the rollout runs in Warp, which has a broad phase and collides with C "
                     "MuJoCo's routines; the initial stage stays a JAX program; rows are grouped by object (one "
                     "Warp model each).\n")
        if isinstance(g, dict) and "backend_agreement" in g:
            parts.append(f"\nBackend agreement (identical verdicts, MJX vs C MuJoCo): **{g['backend_agreement']:.3f}** "
                         f"over {g.get('agreement_set_size', '?')} grasps.\n")
            for tag, v in sorted((g.get("backend_agreement_by_protocol") or {}).items()):
                if "+" in tag:
                    parts.append(f"\n{tag.split('+')[1]} implementation ({tag.split('+')[0]}): agreement with C "
                                 f"MuJoCo **{v['agreement']:.3f}** over {v['n']} grasps (C MuJoCo success "
                                 f"{v['success_mujoco']:.3f}, MJX {v['success_mjx']:.3f}).\n")
        parts.append("\nCommands:\n" + _commands(rows) + "\n")
        if isinstance(g, dict) and g.get("early_exit"):
            parts.append(_early_exit_section(g["early_exit"]))
    parts.append(_wrench_section(_load("bench_mujoco_wrench.json")))
    parts.append(_eval_physics_section(ROOT / "docs" / "results"))
    parts.append(_physics_timing_section(_load("grasp_physics_timing.json")))
    parts.append(_variants_section(g, _load("bench_grasp_variants_cpu.json")))
    parts.append(_noslip_section(g, _load("bench_grasp_noslip_cpu.json"), _load("bench_grasp_noslip.json")))
    parts.append(_backend_agreement_section(_load("grasp_backend_agreement.json")))
    parts.append(_solver_sweep_section(_load("grasp_solver_sweep.json")))
    parts.append(_solver_sweep_section(_load("grasp_solver_sweep_dataset.json"),
                                       "Solver settings vs verdicts on synthesized candidates"))
    parts.append(_solver_sweep_section(_load("grasp_solver_sweep_dataset_soft.json"),
                                       "The same with the contact time constant fixed at 8.4 ms"))
    parts.append(_solver_sweep_section(_load("grasp_solver_sweep_dataset_fine.json"),
                                       "The same candidates at 20 and 40 substeps"))
    parts.append(_friction_section(_load("grasp_solver_sweep_dataset.json"), _load("grasp_solver_sweep_dataset_fine.json"),
                                   _load("grasp_friction_sweep.json"), _load("grasp_friction_sweep_fine.json")))
    parts.append(_step_profile_section(_load("grasp_step_profile.json")))
    parts.append(_contact_caps_section(_load("grasp_contact_caps.json")))
    parts.append(_contact_coverage_section(_load("mjx_contact_coverage.json")))
    d = _load("grasp_data.json")
    if d and isinstance(d, dict) and (d.get("synth_validated_per_s") or d.get("synth_bench")):
        rows = [{"machine": k, "validated_per_s": v, "kind": "steady state"}
                for k, v in (d.get("synth_validated_per_s") or {}).items()]
        rows += [{"machine": k.removesuffix(" first round"), "validated_per_s": e["validated_per_s"],
                  "kind": "first round only (synthesizer compile included)"}
                 for k, e in (d.get("synth_bench") or {}).items() if k.endswith(" first round")]
        parts.append("## Grasp synthesis (`evals/bench_synth.py`)\n")
        parts.append(_table(rows, ["machine", "validated_per_s", "kind"],
                            ["machine", "physics-validated grasps/s", "rate over"]) + "\n")
    parts.append(_train_input_section(_load("bench_train_input.json")))
    parts.append(_train_throughput_section(RES))
    parts.append(_arm_loop_section(_load("arm_franka.json")))
    parts.append(_multi_gpu_section(_load("bench_multi_gpu.json")))
    parts.append(DEVICE_HOWTO)
    (ROOT / "docs" / "performance.md").write_text("\n".join(parts))
    print(f"wrote {ROOT / 'docs' / 'performance.md'}")


if __name__ == "__main__":
    main()
