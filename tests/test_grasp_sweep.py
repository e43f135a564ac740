"""The guidance-scale sweep of ``sdjax-eval --exp grasp_multidex``: which settings run, option parsing, and the
success-against-penetration figure drawn from a results record."""

from __future__ import annotations

import argparse
import re

import numpy as np
import pytest

from experiments import grasp_multidex as gm
from sdjax.sim import GraspVerdicts
from sdjax.viz.figures import guidance_sweep


def test_sweep_labels_order_dedupe_and_keep_both_main_rows():
    assert gm.sweep_labels(0.1, (0.5, 1.0)) == [("without_guidance", 0.0), ("with_guidance", 0.1),
                                                ("lambda_0.5", 0.5), ("lambda_1", 1.0)]
    # values already present are not run twice; the order is by lambda
    assert gm.sweep_labels(0.5, (1.0, 0.5, 0.0, 0.25)) == [("without_guidance", 0.0), ("lambda_0.25", 0.25),
                                                          ("with_guidance", 0.5), ("lambda_1", 1.0)]
    # --guidance-scale 0 still yields both rows the tables read
    assert [lab for lab, _ in gm.sweep_labels(0.0, ())] == ["without_guidance", "with_guidance"]


def test_scales_option_parsing():
    assert gm._scales("0.5,1") == (0.5, 1.0)
    assert gm._scales("") == ()
    with pytest.raises(argparse.ArgumentTypeError, match="comma-separated"):
        gm._scales("0.5;1")
    with pytest.raises(argparse.ArgumentTypeError, match=">= 0"):
        gm._scales("-1")
    p = argparse.ArgumentParser()
    gm.add_eval_arguments(p)
    assert p.parse_args([]).guidance_sweep == (0.5, 1.0)
    assert p.parse_args(["--guidance-sweep", ""]).guidance_sweep == ()


def _metrics(success, pen, pen_all):
    return {"success_all": success, "penetration_mm": pen, "mean_penetration_all_mm": pen_all,
            "diversity_rad": 0.1, "grasps": 10}


def test_figure_plots_each_lambda_at_its_penetration_and_success(tmp_path):
    rows = gm.sweep_labels(0.1, (1.0,))
    rec = {"sweep": [{"label": lab, "lambda": lam} for lab, lam in rows],
           "scenediffuser": {"without_guidance": _metrics(0.5, 20.0, 9.0), "with_guidance": _metrics(0.45, 15.0, 6.0),
                             "lambda_1": _metrics(0.3, float("nan"), 2.0)},  # nan: no successful grasp
           "strict": {"without_guidance": _metrics(0.2, 18.0, 9.0), "with_guidance": _metrics(0.1, 12.0, 6.0)}}
    ref = [(0.0, 58.91, 19.07), (1.0, 48.91, 14.53)]
    out = tmp_path / "sweep.png"
    fig = guidance_sweep(rec, out, reference=ref)
    assert out.stat().st_size > 1000
    left, right = fig.axes
    sd, strict, paper = left.lines
    np.testing.assert_allclose(sd.get_xydata(), [[20.0, 50.0], [15.0, 45.0]])  # the nan point is left out
    np.testing.assert_allclose(strict.get_xydata(), [[18.0, 20.0], [12.0, 10.0]])
    np.testing.assert_allclose(paper.get_xydata(), [[19.07, 58.91], [14.53, 48.91]])
    np.testing.assert_allclose(right.lines[0].get_xydata(), [[9.0, 50.0], [6.0, 45.0], [2.0, 30.0]])
    with pytest.raises(ValueError, match="no protocol results"):
        guidance_sweep({"sweep": rec["sweep"]})


def test_render_merges_only_runs_of_the_same_setting_with_equal_unguided_rows():
    import render_grasp as rg
    base = {"checkpoint": "runs/c", "step": 10, "objects": ["a"], "per_object": 4, "backend": "mujoco"}

    def rec(rows, cmd, succ0=0.5, **kw):
        r = {**base, **kw, "command": cmd, "sweep": [{"label": lab, "lambda": lam} for lab, lam in rows],
             "scenediffuser": {lab: _metrics(succ0 if lam == 0 else 0.1 + lam, 5.0, 5.0) for lab, lam in rows}}
        return r

    main = rec(gm.sweep_labels(0.1, (1.0,)), "main")
    small = rec(gm.sweep_labels(0.01, (0.1,)), "small")  # 0.1 is already in main: not duplicated
    other_step = rec(gm.sweep_labels(0.02, ()), "other", step=11)
    other_noise = rec(gm.sweep_labels(0.03, ()), "noise", succ0=0.25)
    merged = rg.merge_sweeps(main, [("s", small), ("o", other_step), ("n", other_noise)])
    assert merged == ["small"]
    assert [r["lambda"] for r in main["sweep"]] == [0.0, 0.01, 0.1, 1.0]
    assert main["scenediffuser"]["lambda_0.01"]["success_all"] == pytest.approx(0.11)
    assert main["scenediffuser"]["with_guidance"]["success_all"] == pytest.approx(0.2)  # main's own row kept


def test_evaluate_runs_one_physics_call_per_protocol_and_maps_verdicts_back(monkeypatch, capsys, tmp_path):
    """Every setting's grasps go into one physics call per protocol (so MJX compiles and fills each piece bucket
    once); each setting's metrics come from its own rows of that call's verdicts."""
    import experiments

    cfg = experiments.load_config("grasp_multidex", "demo", {})
    names = ["contactdb+cube_small", "ycb+pear"]
    per = 3
    calls, exits = [], []

    def fake_sample(cfg, loaded, object_names, per_object, *, guidance_scale, timing=None, **kw):
        timing.update(sample_s=0.5, compile_and_sample_s=4.0)
        q = np.zeros((len(object_names) * per_object, 33))
        q[:, 0] = guidance_scale  # the setting, readable back from the rows the physics call gets
        q[:, 1] = np.arange(len(q))
        return {"qpos": q, "object_name": np.repeat(np.array(object_names), per_object),
                "object_rot_mat": np.tile(np.eye(3), (len(q), 1, 1))}

    def fake_physics(hand, nm, qpos, object_name, protocol, backend, workers=None, timings=None, log=None,
                     early_exit=False, padded=True):
        assert padded  # the default scene: the pieces padded to the shared shape
        calls.append((protocol.name, backend, len(qpos), sorted(set(np.round(qpos[:, 0], 6)))))
        exits.append(early_exit)
        timings.update(run_s=2.0, compile_s=1.0)
        log(f"stage line of {protocol.name}")  # the physics test's own stage lines reach the eval's stderr log
        # a setting passes its rows with an odd row index under "strict", all of its rows under "scenediffuser"
        ok = np.ones(len(qpos), bool) if protocol.name == "scenediffuser" else qpos[:, 1] % 2 == 1
        ok = ok & (qpos[:, 0] < 0.5)  # lambda 1 fails everything
        if protocol.name == "strict":  # the verdicts behind them: failing rows let go in the +y push (third phase)
            B = len(qpos)
            d_ok = np.ones((B, 6), bool)
            d_ok[~ok, 2] = False
            timings["verdicts"] = GraspVerdicts(success=ok, displacement=np.zeros((B, 6)), direction_ok=d_ok,
                                                init_penetration=np.zeros(B), settle_displacement=np.zeros(B),
                                                targets=np.zeros((B, 30)), finite=np.ones(B, bool),
                                                protocol="strict", backend=backend)
        return ok, 3.0

    sweeps = []

    def fake_sweep(cfg, loaded, object_names, per_object, scales, *, timing=None, **kw):
        sweeps.append(list(scales))
        out = []
        for lam in scales:
            out.append(fake_sample(cfg, loaded, object_names, per_object, guidance_scale=lam, timing=timing))
        return out

    monkeypatch.setattr(gm, "sample_grasps", fake_sample)
    monkeypatch.setattr(gm, "sample_grasps_sweep", fake_sweep)
    monkeypatch.setattr(gm, "physics_test", fake_physics)
    monkeypatch.setattr(gm, "grasp_penetrations", lambda kin, q, on, nm: (np.zeros(len(q)), np.full(len(q), 0.002)))
    monkeypatch.setattr(gm, "summarize", lambda kin, q, on, success, nm, mu, sd, pen=None, pen_sdf=None: {
        "success_all": float(np.mean(success)), "rows": q[:, 1].tolist(), "lam": sorted(set(q[:, 0].tolist()))})
    args = argparse.Namespace(objects=names, per_object=per, guidance_scale=0.1, guidance_sweep=(1.0,), seed=0,
                              euler_rotations=False, guidance_clip=0.1, original_frame=False,
                              original_back_transform=False, no_clip_x0=False, sim="mjx", workers=None,
                              mjx_impl="jax", protocol=["scenediffuser", "strict"], strict_sim="mujoco")
    partial = []
    args.on_partial = lambda r: partial.append(sorted(k for k in ("scenediffuser", "strict") if k in r))
    loaded = argparse.Namespace(meta={}, command="")
    rec = gm.evaluate(cfg, loaded, args)
    err = capsys.readouterr().err
    for proto in ("scenediffuser", "strict"):  # indented under the protocol's own line, with the elapsed time
        assert re.search(rf"sdjax-eval \[ *\d+\.\d s\]   stage line of {proto}\n", err), err
    # one call per protocol, each with all 3 settings x 6 grasps; --strict-sim moves strict alone to C MuJoCo
    assert calls == [("scenediffuser", "mjx", 18, [0.0, 0.1, 1.0]), ("strict", "mujoco", 18, [0.0, 0.1, 1.0])]
    assert rec["backend_by_protocol"] == {"scenediffuser": "mjx", "strict": "mujoco"}
    # by default each grasp stops at its first failed phase (the verdict is decided there); --full-rollouts: no
    assert exits == [True, True] and rec["early_exit"] is True
    assert partial == [["scenediffuser"]]  # the record is saved once between the two protocols
    assert sweeps == [[1.0]]  # the lambdas beyond the two main rows are drawn in one call
    assert rec["timing"]["lambda_1_strict"]["scales_in_call"] == 1
    assert "scales_in_call" not in rec["timing"]["with_guidance_strict"]
    for label, lam in (("without_guidance", 0.0), ("with_guidance", 0.1), ("lambda_1", 1.0)):
        for proto in ("scenediffuser", "strict"):
            m = rec[proto][label]
            assert m["lam"] == [lam] and m["rows"] == list(range(6))
        assert rec["scenediffuser"][label]["success_all"] == (0.0 if lam == 1.0 else 1.0)
        assert rec["strict"][label]["success_all"] == (0.0 if lam == 1.0 else 0.5)
        # each setting counts the failure phases of its own rows; a physics call without verdicts counts none
        fp = rec["strict"][label]["failure_phases"]
        assert (fp["pass"], fp["+y"], sum(fp.values())) == ((0, 6, 6) if lam == 1.0 else (3, 3, 6))
        assert "failure_phases" not in rec["scenediffuser"][label]
        t = rec["timing"][f"{label}_strict"]
        assert t["grasps"] == 6 and t["grasps_in_batch"] == 18 and t["simulate_s"] == 2.0 and t["compile_s"] == 1.0
    exits.clear()
    args.full_rollouts = True
    args.save_grasps = str(tmp_path / "evaluated.npz")
    assert gm.evaluate(cfg, loaded, args)["early_exit"] is False and exits == [False, False]
    assert set(rec["_grasps"]) == {"without_guidance", "with_guidance"}
    # --save-grasps: every setting's rows with the verdicts of the first protocol (scenediffuser: lambda 1 fails)
    z = np.load(args.save_grasps)
    assert str(z["kind"]) == "evaluated_grasps" and str(z["protocol"]) == "scenediffuser"
    assert list(z["setting"]) == ["without_guidance"] * 6 + ["with_guidance"] * 6 + ["lambda_1"] * 6
    np.testing.assert_allclose(z["lambda"], z["qpos"][:, 0], atol=1e-6)  # the rows of their own setting
    assert z["success"].tolist() == [True] * 12 + [False] * 6 and "qpos_sampled" not in z.files


@pytest.mark.parametrize("mode", ["div_var", "normal"])
def test_per_sample_lambda_equals_the_guide_scale(mode):
    """The sweep's guide (scale 1 over phi times the sample's own lambda) moves each sample exactly as a guide of
    scale lambda does, clip after the scale included, with a different lambda in every row of one batch."""
    import jax
    import jax.numpy as jnp

    from sdjax.diffusion import Guide, apply_guides

    def phi(x, c):
        return -jnp.sum((x - c["c"]) ** 2)

    lams = jnp.array([0.05, 0.5, 3.0])
    cond = {"c": jnp.linspace(-1.0, 1.0, 3 * 2 * 4).reshape(3, 2, 4)}
    mu = jax.random.normal(jax.random.key(0), (3, 2, 4))
    per = Guide(gm._PerSampleLambda(phi), scale=1.0, mode=mode, clip=0.1, clip_order="after_scale")
    got = apply_guides((per,), mu, {**cond, "guide_lambda": lams}, 5, 0.03)
    for i, lam in enumerate(np.asarray(lams)):
        ref = apply_guides((Guide(phi, scale=float(lam), mode=mode, clip=0.1, clip_order="after_scale"),), mu, cond,
                           5, 0.03)
        np.testing.assert_allclose(np.asarray(got[i]), np.asarray(ref[i]), rtol=1e-6, atol=1e-7)
    d = np.abs(np.asarray(got - mu))
    assert d[0].mean() < 0.9 * d[2].mean()  # the scales differ (lambda 3 is clipped everywhere, 0.05 is not)


def test_render_grasp_lists_gpu_calls_without_a_record(tmp_path):
    import render_grasp as rg

    assert rg.gpu_runs_markdown(tmp_path) == []
    (tmp_path / "grasp_train_h200_x_metrics.jsonl").write_text(
        '{"step": 200, "loss": 0.5, "samples_per_s": 300.0}\n{"step": 400, "loss": 0.25, "samples_per_s": 1300.0}\n'
        '{"step": 600, "loss": 0.125, "samples_per_s": 1400.0}\n')
    (tmp_path / "grasp_eval_h200_stage_log.txt").write_text("# header\nsdjax-eval [ 1.0 s] sampled\n")
    md = "\n".join(rg.gpu_runs_markdown(tmp_path))
    assert "| `docs/results/grasp_train_h200_x_metrics.jsonl` | 600 | 0.1250 | 1300 |" in md
    assert "```\n# header\nsdjax-eval [ 1.0 s] sampled\n```" in md


def test_render_grasp_device_records_list_every_row_and_check_goals_on_the_latest_c_mujoco_record(tmp_path):
    import json

    import render_grasp as rg

    assert rg.device_records_markdown(tmp_path) == []

    def metrics(succ, pen):
        return {"success_1sigma": succ, "success_2sigma": succ, "success_3sigma": succ, "success_all": succ,
                "diversity_rad": 0.2, "penetration_mm": pen, "mean_penetration_all_mm": pen / 2, "grasps": 640}

    def record(step, backend, succ):
        t = {"sample_s": 0.4, "grasps": 640, "grasps_in_batch": 1280, "simulate_s": 32.0, "backend": backend,
             **({"compile_s": 120.0} if backend == "mjx" else {})}
        return {"machine": "h100", "date": "2026-12-23", "step": step, "backend_by_protocol": {"scenediffuser": backend},
                "objects": [f"o{i}" for i in range(10)], "per_object": 64, **({"weights": "ema"} if step == 200 else {}),
                "early_exit": True, "guidance_scale": 0.1, "command": f"eval {backend} {step}",
                "training": {"command": "train"}, "sweep": [],
                "scenediffuser": {"without_guidance": metrics(succ, 20.0), "with_guidance": metrics(succ - 0.01, 9.0)},
                "timing": {f"{lab}_scenediffuser": t for lab in ("without_guidance", "with_guidance")}}

    for name, rec in (("grasp_multidex_h100_mjx_s1.json", record(100, "mjx", 0.5)),
                      ("grasp_multidex_h100_mujoco_s1.json", record(100, "mujoco", 0.8)),
                      ("grasp_multidex_h100_mujoco_s2.json", record(200, "mujoco", 0.9))):
        (tmp_path / name).write_text(json.dumps(rec))
    md = "\n".join(rg.device_records_markdown(tmp_path))
    assert md.count("| scenediffuser | with guidance |") == 3 and md.count("| scenediffuser | without guidance |") == 3
    assert "| `grasp_multidex_h100_mjx_s1.json` | scenediffuser | mjx | 0.40 / 0.40 | 1280 | 32.0 | 120.0 |" in md
    # which weights sampled (raw where the record does not say) and objects x rotations
    assert md.count("| h100 | 100 | raw | 10 x 64 |") == 4 and md.count("| h100 | 200 | ema | 10 x 64 |") == 2
    # the goals are checked on the latest step's record: 89 % with guidance, 9 mm
    assert "(h100, lambda = 0.1), `grasp_multidex_h100_mujoco_s2.json`" in md
    assert "success (all) 89.00 % with guidance: meets >= 75 %" in md and "penetration 9.00 mm: meets < 10 mm" in md


def test_render_grasp_protocol_compare_and_rigid_goal_lines(tmp_path):
    """The sticking-friction sections: paired shares and per-object rates as written, and the goals bullet."""
    import json

    import render_grasp as rg

    row = lambda p, s, o: {"protocol": p, "seconds": 12.0, "success": s, "diversity_rad": 0.2,  # noqa: E731
                           "penetration_mm": 8.0, "per_object": {"o1": o}}
    rec = {"command": "cmp", "machine": "cpu", "date": "2026-12-24",
           "files": [{"grasps_file": "a/g.npz", "grasps": 10, "first": 5, "objects": "o1",
                      "rows": [row("scenediffuser", 0.3, 0.25), row("scenediffuser_rigid", 0.7, 0.75)],
                      "paired": [{"protocol": "scenediffuser_rigid", "both": 0.2, "reference_only": 0.1,
                                  "other_only": 0.5, "neither": 0.2}]}]}
    md = "\n".join(rg.protocol_compare_markdown([rec]))
    assert ("| `g.npz` (first 5 of each of o1) | `scenediffuser_rigid` | 10 | 70.00 | 0.200 | 8.00 | 20.00 | 10.00 | "
            "50.00 | 12 |") in md
    assert "| o1 | 25.00 | 75.00 |" in md and "- `cmp` (cpu, 2026-12-24)" in md
    assert rg.rigid_goal_lines(tmp_path) == []
    m = lambda s: {"success_all": s, "penetration_mm": 9.0, "diversity_rad": 0.25}  # noqa: E731
    (tmp_path / "grasp_multidex_h200_x.json").write_text(json.dumps({
        "machine": "h200", "step": 7, "scenediffuser": {"without_guidance": m(0.5), "with_guidance": m(0.4)},
        "scenediffuser_rigid": {"without_guidance": m(0.9), "with_guidance": m(0.8)},
        "timing": {"with_guidance_scenediffuser_rigid": {"simulate_s": 300.0, "grasps_in_batch": 1280}}}))
    (line, _), = [rg.rigid_goal_lines(tmp_path)]
    assert "success 90.00 / 80.00 % without / with guidance where `scenediffuser` gives 50.00 / 40.00 %" in line
    assert "300.0 s for 1280 grasps" in line


def test_eval_objects_expands_the_split_names():
    import experiments
    from sdjax.data import objects

    cfg = experiments.load_config("grasp_multidex", "demo", {})
    assert gm.eval_objects(cfg, None) == gm.eval_objects(cfg, ["unseen"]) == objects.list_objects("unseen")
    assert gm.eval_objects(cfg, ["seen"]) == objects.list_objects("seen")
    assert gm.eval_objects(cfg, ["ycb+pear", "seen"]) == ["ycb+pear", "seen"]  # names as given when mixed


def test_sweep_program_takes_the_clouds_as_arguments_not_constants():
    """The jitted sweep must not bake the object clouds into its XLA program (XLA folds the encoder's sorts over
    constants at compile time, minutes for PointNet++ on 640 x 2048 points), and each lambda's row must equal the
    sampler run alone with that lambda."""
    import jax
    import jax.numpy as jnp

    G = 3
    points = jnp.arange(G * 5 * 3, dtype=jnp.float32).reshape(G, 5, 3)

    def sampler(pts, extra, key, shape):  # a stand-in with the real sampler's signature
        noise = jax.random.normal(key, shape)
        return noise + jnp.sort(pts, axis=1).sum((1, 2))[:, None, None] * extra["guide_lambda"][:, None, None]

    run = gm.sweep_program(sampler, G)
    extra = {"obj_index": jnp.arange(G)}
    key = jax.random.key(1)
    lams = jnp.array([0.5, 2.0])
    jaxpr = jax.make_jaxpr(run)(lams, points, extra, key)
    assert not any(np.shape(c) == points.shape for c in jaxpr.consts)
    out = run(lams, points, extra, key)
    assert out.shape == (2, G, 1, 27)
    for i, lam in enumerate([0.5, 2.0]):
        ref = sampler(points, {**extra, "guide_lambda": jnp.full((G,), lam)}, key, (G, 1, 27))
        np.testing.assert_allclose(np.asarray(out[i]), np.asarray(ref), rtol=1e-6)


def test_default_dataset_falls_back_to_the_shipped_one_only_when_unbuilt(tmp_path, monkeypatch, capsys):
    shipped = tmp_path / "shipped" / "grasps.npz"
    shipped.parent.mkdir()
    shipped.write_bytes(b"x")
    monkeypatch.setattr(gm, "SHIPPED_DATASET", shipped)
    monkeypatch.chdir(tmp_path)
    assert gm.resolve_dataset(gm.DEFAULT_DATASET) == shipped  # nothing built at runs/...: the shipped file
    assert gm.resolve_dataset("other/grasps.npz").as_posix() == "other/grasps.npz"  # an explicit path is kept
    built = tmp_path / gm.DEFAULT_DATASET
    built.parent.mkdir(parents=True)
    built.write_bytes(b"y")
    assert gm.resolve_dataset(gm.DEFAULT_DATASET).as_posix() == gm.DEFAULT_DATASET  # a built dataset wins


def test_load_grasps_reads_the_shipped_dataset_when_the_default_is_unbuilt(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no runs/data/multidex_like/grasps.npz here
    ds = gm.load_grasps(gm.GraspData())
    assert "shipped" in capsys.readouterr().err
    seen, unseen = gm._split_objects("multidex")
    names = set(ds.object_name.tolist())
    # the shipped file covers the split's objects (the unseen ones too, as MultiDex does); training keeps the seen
    assert ds.success_scenediffuser.sum() > 0 and set(seen) <= names <= set(seen) | set(unseen)


def test_refine_flags_map_to_a_refine_config_and_default_to_off():
    p = argparse.ArgumentParser()
    gm.add_eval_arguments(p)
    assert gm.refine_config(p.parse_args([])) is None  # the original's raw samples by default
    rc = gm.refine_config(p.parse_args(["--refine-steps", "30", "--refine-attract-mm", "6", "--refine-tolerance-mm",
                                        "2", "--refine-joints-only", "--refine-close-steps", "5"]))
    assert (rc.steps, rc.attract_mm, rc.pen_tolerance_mm, rc.refine_translation, rc.close_steps) == (
        30, 6.0, 2.0, False, 5)
    assert gm.refine_config(p.parse_args(["--refine-close-steps", "4"])).steps == 0  # closing alone
    # the scorer term reads the --rerank-scorer; reranking is off and rerank_options says so
    assert gm.rerank_options(p.parse_args([])) == (None, 1)
    with pytest.raises(ValueError, match="needs --rerank-scorer"):
        gm.refine_config(p.parse_args(["--refine-steps", "5", "--refine-score-weight", "1"]))
    rc = gm.refine_config(p.parse_args(["--refine-steps", "5", "--refine-score-weight", "2", "--rerank-scorer", "x"]))
    assert rc.w_score == 2.0
    with pytest.raises(FileNotFoundError, match="evals/grasp_scorer.py"):
        gm.rerank_options(p.parse_args(["--rerank-scorer", "no_such_scorer.npz"]))
    with pytest.raises(ValueError, match="expected >= 0"):
        gm.refine_config(p.parse_args(["--refine-steps", "-1"]))
    with pytest.raises(ValueError, match="attract"):
        gm.refine_config(p.parse_args(["--refine-steps", "5", "--refine-attract-mm", "0"]))


def test_score_guidance_flags_need_a_scorer_and_map_to_the_guide_settings():
    p = argparse.ArgumentParser()
    gm.add_eval_arguments(p)
    assert gm.score_guidance_options(p.parse_args([]), None) is None  # off by default
    with pytest.raises(ValueError, match="needs --rerank-scorer"):
        gm.score_guidance_options(p.parse_args(["--score-guidance", "1"]), None)
    sc = object()
    sg = gm.score_guidance_options(p.parse_args(["--score-guidance", "0.5", "--score-guidance-t-max", "7",
                                                 "--score-guidance-clip", "0.02"]), sc)
    assert (sg.scorer, sg.weight, sg.t_max, sg.clip) == (sc, 0.5, 7, 0.02)
    with pytest.raises(ValueError, match="expected >= 0"):
        gm.score_guidance_options(p.parse_args(["--score-guidance", "-1"]), sc)
    with pytest.raises(ValueError, match="clip > 0"):
        gm.score_guidance_options(p.parse_args(["--score-guidance", "1", "--score-guidance-clip", "0"]), sc)


def test_rerank_depth_cap_flag_needs_a_scorer_and_a_depth():
    p = argparse.ArgumentParser()
    gm.add_eval_arguments(p)
    assert gm.rerank_max_depth(p.parse_args([])) is None  # no cap by default
    assert gm.rerank_max_depth(p.parse_args(["--rerank-scorer", "s.npz", "--rerank-max-depth-mm", "8"])) == 8.0
    with pytest.raises(ValueError, match="needs --rerank-scorer"):
        gm.rerank_max_depth(p.parse_args(["--rerank-max-depth-mm", "8"]))
    with pytest.raises(ValueError, match="expected >= 0 mm"):
        gm.rerank_max_depth(p.parse_args(["--rerank-scorer", "s.npz", "--rerank-max-depth-mm", "-1"]))


def test_render_grasp_pairs_scorers_on_the_same_candidates_and_checks_guidance_on_the_raw_samples(tmp_path):
    import json

    import render_grasp as rg

    def metrics(succ, pen):
        return {"success_1sigma": succ, "success_2sigma": succ, "success_3sigma": succ, "success_all": succ,
                "diversity_rad": 0.2, "penetration_mm": pen, "mean_penetration_all_mm": pen, "grasps": 640}

    def record(succ_wo, succ_w, pen_wo, pen_w, rerank=None, refine=None, step=7):
        return {"machine": "h100", "date": "2026-12-23", "step": step, "weights": "ema", "objects": ["a", "b"], "per_object": 64,
                "guidance_scale": 0.1, "rerank": rerank, "refine": refine, "score_guidance": None,
                "scenediffuser": {"without_guidance": metrics(succ_wo, pen_wo),
                                  "with_guidance": metrics(succ_w, pen_w)}}

    ref = {"steps": 60}
    sq = record(0.62, 0.58, 12.0, 12.5, {"scorer": "sq.npz", "k": 32}, ref)
    recs = {"grasp_multidex_h100_s7_plain.json": record(0.55, 0.50, 12.5, 11.8, {"scorer": "plain.npz", "k": 32}, ref),
            "grasp_multidex_h100_s7_sq.json": sq,
            # another K: other candidates, never paired
            "grasp_variants_h100_s7_k16.json": record(0.40, 0.30, 9.0, 9.0, {"scorer": "x.npz", "k": 16}, ref),
            # the raw samples of the same checkpoint: guidance lowers the depth at equal success
            "grasp_variants_h100_s7_raw.json": record(0.30, 0.31, 18.4, 12.7),
            # the raw samples of another checkpoint step: not this model's
            "grasp_variants_h100_s8_raw.json": record(0.30, 0.10, 18.4, 30.0, step=8)}
    for name, r in recs.items():
        (tmp_path / name).write_text(json.dumps(r))
    md = "\n".join(rg.scorer_pairs_markdown(tmp_path))
    assert md.count("\n- ") == 1 and "x.npz" not in md
    assert ("best 64 of 2048 per object: `plain.npz` (`grasp_multidex_h100_s7_plain.json`) -> `sq.npz` "
            "(`grasp_multidex_h100_s7_sq.json`): without guidance 55.00 -> 62.00 % (12.50 -> 12.00 mm); "
            "with guidance 50.00 -> 58.00 % (11.80 -> 12.50 mm)") in md
    goals = "\n".join(rg.goals_markdown(sq, tmp_path))
    assert "guidance against lambda = 0: penetration 12.00 -> 12.50 mm, success -4.00 points: misses" in goals
    assert goals.count("raw samples of the same checkpoint") == 1
    assert ("(no refinement, no reranking; `grasp_variants_h100_s7_raw.json`, h100): success 30.00 -> 31.00 % "
            "(+1.00 points), penetration 18.40 -> 12.70 mm: meets") in goals
    assert "on another card" not in goals and "run-to-run noise" not in goals  # no repeat on another machine yet
    # a record that is itself the raw pipeline gets no such line
    assert "raw samples" not in "\n".join(rg.goals_markdown(recs["grasp_variants_h100_s7_raw.json"], tmp_path))
    # the same evaluation repeated on an H200: its line names that record; the raw samples (h100) still count
    rep = dict(sq, machine="h200", date="2026-12-24")
    rep["scenediffuser"] = {"without_guidance": metrics(0.61, 11.0), "with_guidance": metrics(0.60, 12.0)}
    (tmp_path / "grasp_multidex_h200_s7_sq.json").write_text(json.dumps(rep))
    goals = "\n".join(rg.goals_markdown(rep, tmp_path))
    assert ("the same checkpoint, pipeline and seed on h100 (2026-12-23, `grasp_multidex_h100_s7_sq.json`): success "
            "62.00 -> 58.00 % (-4.00 points), penetration 12.00 -> 12.50 mm") in goals
    assert goals.count("the same checkpoint, pipeline and seed") == 1  # not the other scorer's or K's records
    assert "`grasp_variants_h100_s7_raw.json`, h100): success 30.00 -> 31.00 %" in goals
    assert "measured on h200, not the H100" in goals


def test_render_grasp_bins_seen_object_success_by_candidate_pass_rate(tmp_path):
    import json

    import render_grasp as rg

    names = [f"obj{i:02d}" for i in range(48)]
    counts = {n: 4 * i for i, n in enumerate(names)}  # 0, 4, ..., 188 validated of 400 candidates each
    (tmp_path / "grasp_data.json").write_text(json.dumps({"grasps_per_object": counts,
                                                          "candidates_per_object": {n: 400 for n in names}}))
    rate = {n: counts[n] / 400 for n in names}  # 0.00, 0.01, ..., 0.47
    # success rises with the pass rate except one object: a rank correlation just below 1
    succ = {n: min(1.0, i / 40) for i, n in enumerate(names)}
    succ["obj47"] = 0.0
    per = {n: {"n": 16, "success_rate": v} for n, v in succ.items()}
    rec = {"machine": "cpu", "step": 5, "objects": names, "per_object": 16,
           "scenediffuser": {"without_guidance": {"success_all": 0.5, "per_object": per}}}
    (tmp_path / "grasp_variants_cpu_seen.json").write_text(json.dumps(rec))
    # a record of the 10 unseen objects is not a seen-objects record
    (tmp_path / "grasp_variants_cpu_unseen.json").write_text(json.dumps(dict(rec, objects=names[:10])))
    md = "\n".join(rg.seen_objects_data_markdown(tmp_path))
    rows = [line for line in md.splitlines() if line.startswith("| `")]
    assert len(rows) == 1 and "`grasp_variants_cpu_seen.json` | cpu | 5 | 16 |" in rows[0]
    from scipy.stats import spearmanr

    rho = spearmanr([succ[n] for n in names], [rate[n] for n in names]).statistic
    assert f"| {rho:.2f} |" in rows[0] and 0.5 < rho < 1
    # pass rate below 0.05: obj00-obj04 at 0, 2.5, 5, 7.5, 10 % -> mean 5.0 %; >= 0.3: obj30-obj47
    assert "| 5.0 % (5) |" in rows[0]
    top = [succ[n] for n in names if rate[n] >= 0.3]
    assert len(top) == 18 and f"| {100 * sum(top) / len(top):.1f} % (18) |" in rows[0]
    assert rows[0].endswith("| obj00 0 % (0.000, 0), obj47 0 % (0.470, 188), obj01 2 % (0.010, 4), "
                            "obj02 5 % (0.020, 8), obj03 8 % (0.030, 12) |")
    (tmp_path / "grasp_data.json").unlink()
    assert rg.seen_objects_data_markdown(tmp_path) == []


def test_training_keeps_only_the_splits_seen_objects(monkeypatch):
    """The shipped dataset holds the unseen objects' grasps too; ``train_data`` must drop them."""
    from sdjax.data import grasp_dataset as gd
    from sdjax.geometry.rotations import matrix_to_rot6d

    seen, unseen = gm._split_objects("multidex")
    rng = np.random.default_rng(0)
    q = np.concatenate([rng.normal(scale=0.05, size=(6, 3)), np.tile(np.asarray(matrix_to_rot6d(np.eye(3))), (6, 1)),
                        rng.uniform(0.0, 0.3, size=(6, 24))], axis=1)
    names = np.array([seen[0]] * 3 + [unseen[0]] * 3)
    ds = gd.make_grasp_dataset(q, names, success_scenediffuser=np.ones(6, bool))
    monkeypatch.setattr(gm, "load_grasps", lambda d: ds)
    monkeypatch.setattr(gm, "training_cloud", lambda d, n: rng.normal(size=(4096, 3)))
    data = gm.train_data(gm.CONFIG)
    assert data.object_names == (seen[0],) and len(data.x) == 3
