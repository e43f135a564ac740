"""sdjax-synth pipeline: a short run on one primitive yields physics-validated grasps (C MuJoCo); the CLI writes a
dataset that round-trips through load_grasp_dataset; resume skips finished objects and redoes stale shards."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sdjax.data import grasp_dataset as gd
from sdjax.data.multidex import read_object_pcds
from sdjax.synth import PRESETS, load_shard, settings_hash, shard_path

OBJ = "contactdb+cube_medium"
# One small configuration for the whole file, so the synthesizer compiles once.
CFG = PRESETS["small"].replace(objects=(OBJ,), per_object=1, batch=8, max_candidates=8, workers=1,
                               contact_points_per_link=8, object_points=128,
                               synth=dataclasses.replace(PRESETS["small"].synth, num_steps=100))


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    from sdjax.cli.synth import run

    out = tmp_path_factory.mktemp("synth")
    stats = run(CFG, out, progress=False, command="test", preset="test")
    return out, stats


def test_short_run_yields_validated_grasps(out_dir):
    out, stats = out_dir
    s = load_shard(shard_path(out, OBJ))
    assert len(s.qpos) == 8 and s.batches == 1
    assert s.num_validated >= 1, f"no candidate passed the scenediffuser test: energies {s.energy}"
    # The validated grasps really pass when re-tested from the stored qpos (C MuJoCo is deterministic).
    from sdjax.data.objects import get_object
    from sdjax.robots import load_hand
    from sdjax.sim import evaluate_grasps

    q = s.qpos[s.success_scenediffuser]
    v = evaluate_grasps(load_hand("shadowhand"), get_object(OBJ), q, protocol="scenediffuser", workers=1)
    assert v.success.all()
    assert stats["grasps_total"] == s.num_validated
    assert stats["candidate_pass_rate"] == pytest.approx(s.num_validated / 8)
    assert np.isfinite(stats["penetration_mm"]) and stats["penetration_mm"] < 30.0
    # the SDF depth of the same validated grasps, recomputed here from the shard and the object's SDF grid
    from sdjax.synth import grasp_penetration_sdf

    ref = 1000.0 * grasp_penetration_sdf(load_hand("shadowhand"), get_object(OBJ), q).mean()
    assert stats["penetration_sdf_mm"] == pytest.approx(ref, abs=1e-6)


def test_cli_dataset_round_trips(out_dir):
    out, stats = out_dir
    ds = gd.load_grasp_dataset(out / "grasps.npz")
    s = load_shard(shard_path(out, OBJ))
    assert len(ds) == 8 and set(ds.object_name) == {OBJ}
    np.testing.assert_array_equal(ds.qpos, s.qpos)
    np.testing.assert_array_equal(ds.success_scenediffuser, s.success_scenediffuser)
    np.testing.assert_array_equal(ds.success_strict, s.success_strict)
    np.testing.assert_allclose(ds.object_rot_mat, np.broadcast_to(np.eye(3), (8, 3, 3)))
    assert ds.metadata["settings_hash"] == settings_hash(CFG)
    assert ds.metadata["stats"]["grasps_per_object"] == {OBJ: s.num_validated}
    # The UR training view keeps the validated rows' hand-object geometry (R_h' = I).
    view = gd.ur_training_view(ds.select(ds.success_scenediffuser))
    assert view["x"].shape == (s.num_validated, 27)
    pcd, nors = read_object_pcds(out / "object_pcds.pkl"), read_object_pcds(out / "object_pcds_nors.pkl")
    assert pcd[OBJ].shape == (4096, 3) and nors[OBJ].shape == (4096, 6)
    np.testing.assert_allclose(nors[OBJ][:, :3], pcd[OBJ])
    assert json.loads((out / "stats.json").read_text())["grasps_total"] == stats["grasps_total"]


def test_resume_keeps_finished_objects_continues_extended_ones_and_redoes_stale_ones(out_dir, monkeypatch):
    import sdjax.synth._rounds as rounds
    from sdjax.cli.synth import run

    out, stats = out_dir
    first = load_shard(shard_path(out, OBJ))
    real = rounds._synth_in_calls
    calls = []

    def counting(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(rounds, "_synth_in_calls", counting)
    again = run(CFG, out, resume=True, progress=False, command="test", preset="test")
    assert calls == [] and again["grasps_total"] == stats["grasps_total"]
    # A larger target under the same settings hash continues the shard: its first 8 candidates are kept as they
    # were and 8 more (the next key block) are appended.
    more = CFG.replace(per_object=100, max_candidates=16)
    assert settings_hash(more) == settings_hash(CFG)
    run(more, out, resume=True, progress=False, command="test", preset="test")
    ext = load_shard(shard_path(out, OBJ))
    assert len(calls) == 1 and len(ext.qpos) == 16 and ext.batches == 2
    np.testing.assert_array_equal(ext.qpos[:8], first.qpos)
    np.testing.assert_array_equal(ext.success_scenediffuser[:8], first.success_scenediffuser)
    assert not np.array_equal(ext.qpos[8:], first.qpos)
    # Other optimiser settings: the shard is stale and is redone from candidate 0.
    other = CFG.replace(seed=CFG.seed + 1)
    run(other, out, resume=True, progress=False, command="test", preset="test")
    s = load_shard(shard_path(out, OBJ))
    assert len(calls) == 2 and s.settings == settings_hash(other) and len(s.qpos) == 8


def test_candidate_keys_match_the_batched_scheme():
    import jax

    from sdjax.synth import candidate_keys, object_key

    base = object_key(0, OBJ)
    k = candidate_keys(base, 5, 6, 4)  # candidates 5..10 = batch 1 rows 1..3, batch 2 rows 0..2
    ref = [jax.random.fold_in(jax.random.fold_in(base, c // 4), c % 4) for c in range(5, 11)]
    for a, b in zip(k, ref):
        np.testing.assert_array_equal(jax.random.key_data(a), jax.random.key_data(b))


def test_adaptive_allocation_fills_one_bucket_chunk_by_need():
    from sdjax.synth._rounds import _allocate, _Obj

    cfg = CFG.replace(allocation="adaptive", chunk=64, per_object=10, max_candidates=100)
    states = [_Obj.start(f"o{i}", None) for i in range(4)]
    # o0: 40 tried, 8 passed (2 missing); o1: fresh; o2, o3 in another bucket, o3 nearly out of budget
    states[0].add(qpos=np.zeros((40, 33)), energy=np.zeros(40), sd=np.arange(40) < 8, st=np.zeros(40, bool),
                  pen=np.zeros(40), tested=np.zeros(40, bool))
    states[3].add(qpos=np.zeros((95, 33)), energy=np.zeros(95), sd=np.zeros(95, bool), st=np.zeros(95, bool),
                  pen=np.zeros(95), tested=np.zeros(95, bool))
    buckets = {"a": [0, 1], "b": [2, 3]}
    alloc = _allocate(states, [0, 1, 2, 3], buckets, cfg)
    # bucket b misses 20 grasps, bucket a 12: b runs, its 64 rows capped by o3's 5 remaining candidates
    assert set(alloc) == {2, 3} and alloc[3] == 5 and sum(alloc.values()) == 64
    alloc = _allocate(states, [0, 1], buckets, cfg)
    assert sum(alloc.values()) == 64 and alloc[1] > alloc[0] >= 1
    fixed = _allocate(states, [0, 3], buckets, CFG.replace(max_candidates=100))
    assert fixed == {0: CFG.batch, 3: 5}


def test_pipeline_config_validation():
    with pytest.raises(ValueError, match="sim_backend"):
        CFG.replace(sim_backend="bullet")
    with pytest.raises(ValueError, match="per_object"):
        CFG.replace(per_object=0)
    with pytest.raises(ValueError, match="unknown preset"):
        PRESETS["huge"]


def test_results_keep_presets_apart(tmp_path, out_dir):
    from sdjax.cli.synth import markdown_table, merge_results

    _, stats = out_dir
    p = tmp_path / "grasp_data.json"
    merge_results(p, stats, preset="small", command="c1")
    rec = merge_results(p, {**stats, "grasps_total": 11600, "complete": False, "unfinished": ["x"]},
                        preset="multidex_like", command="c2")
    assert rec["presets"]["small"]["grasps_total"] == stats["grasps_total"]
    assert rec["grasps_total"] == 11600 and rec["preset"] == "multidex_like" and rec["complete"] is False
    rec = merge_results(p, stats, preset="small", command="c3")  # a later small run leaves the top level alone
    assert rec["grasps_total"] == 11600 and rec["presets"]["small"]["command"] == "c3"
    md = markdown_table(rec)
    assert "Preset `small`" in md and "Preset `multidex_like`" in md and "**Unfinished** (1 objects short)" in md


def test_round_size_runs_the_same_candidates_in_shorter_rounds(tmp_path):
    """``round_size`` 3 (fixed allocation, key blocks of ``batch`` 8) gives the 8 candidates of the one-round run,
    in 3 rounds, with the same settings hash."""
    from sdjax.cli.synth import run

    small = CFG.replace(round_size=3, per_object=100)
    assert settings_hash(small) == settings_hash(CFG)
    run(small, tmp_path, progress=False, command="test", preset="test")
    s = load_shard(shard_path(tmp_path, OBJ))
    assert len(s.qpos) == 8 and s.batches == 3
    one = CFG.replace(per_object=100)
    run(one, tmp_path / "one", progress=False, command="test", preset="test")
    r = load_shard(shard_path(tmp_path / "one", OBJ))
    assert r.batches == 1
    np.testing.assert_allclose(s.qpos, r.qpos, atol=1e-6)
    np.testing.assert_array_equal(s.success_scenediffuser, r.success_scenediffuser)
    # without pipelining (each round's physics before the next synthesis) the same rounds give the same shard
    seq = small.replace(pipeline=False)
    assert settings_hash(seq) == settings_hash(CFG)
    run(seq, tmp_path / "seq", progress=False, command="test", preset="test")
    q = load_shard(shard_path(tmp_path / "seq", OBJ))
    assert q.batches == 3
    np.testing.assert_array_equal(q.qpos, s.qpos)
    np.testing.assert_array_equal(q.success_scenediffuser, s.success_scenediffuser)
    with pytest.raises(ValueError, match="round_size"):
        CFG.replace(round_size=0)


def test_settings_hash_is_stable_for_the_shipped_dataset_and_new_options():
    """The shipped ``assets/grasps_small`` was made before the init/force-closure options existed: at their neutral
    values the ``small`` preset still hashes to what that dataset recorded; any other value changes the hash."""
    from pathlib import Path

    shipped = gd.load_grasp_dataset(Path(__file__).resolve().parents[1] / "assets/grasps_small/grasps.npz")
    cfg = PRESETS["small"]
    assert settings_hash(cfg) == shipped.metadata["settings_hash"]
    for synth, weights in (({"init_roll": "aligned"}, {}), ({"init_distance": "support"}, {}),
                           ({"close_steps": 80}, {}), ({}, {"fc_first_force": 4.0})):
        other = cfg.replace(synth=dataclasses.replace(cfg.synth, **synth),
                            weights=dataclasses.replace(cfg.weights, **weights))
        assert settings_hash(other) != settings_hash(cfg)
    assert settings_hash(cfg.replace(surface_source="collision")) != settings_hash(cfg)
    assert settings_hash(cfg.replace(filter_protocol="scenediffuser:substeps=4")) != settings_hash(cfg)
    assert settings_hash(cfg.replace(filter_protocol="scenediffuser_rigid")) != settings_hash(cfg)
    with pytest.raises(ValueError, match="filter_protocol"):
        cfg.replace(filter_protocol="strict")
    with pytest.raises(ValueError, match="cannot read substeps"):
        cfg.replace(filter_protocol="scenediffuser:substeps=x")
    with pytest.raises(ValueError, match="surface_source"):
        cfg.replace(surface_source="mesh")


def test_bench_synth_records_a_steady_rate_and_keeps_a_single_round_apart(tmp_path):
    """``bench_synth.py --from-stats``: a run of several rounds gives ``synth_validated_per_s[machine]``; a one-round
    run (its synthesis time holds the synthesizer's compile) only a labelled ``"<machine> first round"`` entry."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("bench_synth", Path(__file__).parents[1] / "evals/bench_synth.py")
    bs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bs)
    out = tmp_path / "grasp_data.json"
    out.write_text(json.dumps({"objects": 58, "synth_validated_per_s": {"cpu": 0.5}}))
    one = tmp_path / "one.json"
    one.write_text(json.dumps({"preset": "multidex_like", "command": "sdjax-synth ...", "run": {
        "rounds": 1, "machine": "h200", "synth_s": 20.0, "sim_s": 80.0, "compile_s": 40.0, "validated": 700,
        "candidates": 4000, "steady_validated_per_s": None, "steady_tests_per_s": None}}))
    assert bs.record_run(str(one), str(out)) == 0
    rec = json.loads(out.read_text())
    assert rec["synth_validated_per_s"] == {"cpu": 0.5} and rec["objects"] == 58
    e = rec["synth_bench"]["h200 first round"]
    assert e["validated_per_s"] == pytest.approx(7.0) and e["tests_per_s"] == pytest.approx(50.0)
    assert e["steady"] is False and e["rounds"] == 1
    from sdjax.cli.synth import markdown_table

    md = markdown_table(rec)
    assert "| cpu | 0.500 |" in md and "| h200 first round | 7.000 | the only round of a `multidex_like` run: 700" in md
    assert "not a steady state" in md
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"preset": "multidex_like", "run": {
        "rounds": 3, "machine": "h200", "steady_validated_per_s": 9.5, "steady_tests_per_s": 60.0}}))
    bs.record_run(str(two), str(out))
    rec = json.loads(out.read_text())
    assert rec["synth_validated_per_s"] == {"cpu": 0.5, "h200": 9.5} and "h200 first round" in rec["synth_bench"]
    empty = tmp_path / "none.json"
    empty.write_text(json.dumps({"run": {"rounds": 0, "machine": "h200"}}))
    with pytest.raises(SystemExit, match="no synthesis round"):
        bs.record_run(str(empty), str(out))


def test_objects_flag_expands_split_names():
    from sdjax.cli.synth import build_parser, expand_objects
    from sdjax.data.objects import list_objects

    seen = list_objects("seen")
    assert len(seen) == 48 and len(list_objects("unseen")) == 10
    assert expand_objects(["seen"]) == tuple(seen)
    # a split mixed with names: the split's order, then new names; repeats dropped
    got = expand_objects(["unseen", "cube_small", list_objects("unseen")[0]])
    assert got == tuple(list_objects("unseen")) + ("cube_small",)
    assert build_parser().parse_args(["--objects", "seen"]).objects == ["seen"]


def test_shipped_multidex_like_dataset_matches_its_resumable_shards():
    """``assets/grasps_multidex_like``: the assembled ``grasps.npz`` is exactly its shards (rows, verdicts, in the
    dataset's object order), the shards carry the current preset's settings hash (so ``--resume`` continues them)
    and ``stats.json`` counts what the file holds."""
    root = Path(__file__).resolve().parents[1] / "assets/grasps_multidex_like"
    ds = gd.load_grasp_dataset(root / "grasps.npz")
    parts = sorted((root / "parts").glob("*.npz"))
    assert len(parts) == len(set(ds.object_name.tolist())) >= 48
    rows = 0
    for f in parts:
        s = load_shard(f)
        assert s.settings == settings_hash(PRESETS["multidex_like"])
        m = ds.object_name == s.name
        np.testing.assert_array_equal(ds.qpos[m], s.qpos)
        np.testing.assert_array_equal(ds.success_scenediffuser[m], s.success_scenediffuser)
        np.testing.assert_array_equal(ds.success_strict[m], s.success_strict)
        rows += len(s.qpos)
    assert rows == len(ds.qpos)
    stats = json.loads((root / "stats.json").read_text())
    assert stats["grasps_total"] == int(ds.success_scenediffuser.sum())
    assert stats["candidates"] == len(ds.qpos)


def test_bench_synth_reads_the_steady_rate_from_a_logs_round_lines(tmp_path):
    """``bench_synth.py --from-log``: the real round-line format of ``sdjax-synth``; rounds after the first over the
    wall seconds between the first and the last line."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_synth", Path(__file__).parents[1] / "evals/bench_synth.py")
    bs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bs)
    log = tmp_path / "synth.log"
    line = ("sdjax-synth: round {r} 0/10 objects done, pass 0.33, strict queue 370; {n} rows, {v} validated, synth "
            "347.7 s, physics 420.6 s (compiles so far 0 s), {e} s elapsed\n")
    log.write_text("sdjax-synth: resuming\n" + line.format(r=1, n=960, v=319, e=781) + "noise\n"
                   + line.format(r=2, n=960, v=317, e=1229) + line.format(r=3, n=288, v=45, e=1700))
    assert [r["round_validated"] for r in bs.rounds_from_log(log.read_text())] == [319, 317, 45]
    out = tmp_path / "grasp_data.json"
    bs.record_log(str(log), str(out), "cpu", "sdjax-synth --preset multidex_like")
    e = json.loads(out.read_text())["synth_bench"]["cpu"]
    assert e["validated_per_s"] == pytest.approx((317 + 45) / (1700 - 781))
    assert e["tests_per_s"] == pytest.approx((960 + 288) / (1700 - 781)) and e["steady_rounds"] == 2
    (tmp_path / "one.log").write_text(line.format(r=1, n=1, v=1, e=1))
    with pytest.raises(SystemExit, match="at least two"):
        bs.record_log(str(tmp_path / "one.log"), str(out), "cpu", "")


def test_depth_statistics_do_not_depend_on_the_chunking(out_dir):
    """The per-grasp depths pad every chunk to one size (one compiled program for every object): the padding rows'
    depths never leak into the result, whatever the chunk size, and each grasp's depth is its own."""
    from sdjax.data.objects import get_object
    from sdjax.robots import load_hand
    from sdjax.synth import grasp_penetration, grasp_penetration_sdf

    out, _ = out_dir
    q = load_shard(shard_path(out, OBJ)).qpos  # 8 candidates
    hand, obj = load_hand("shadowhand"), get_object(OBJ)
    for fn in (grasp_penetration, grasp_penetration_sdf):
        ref = np.array([fn(hand, obj, q[i:i + 1], chunk=1)[0] for i in range(len(q))])
        assert np.ptp(ref) > 1e-4  # different grasps, different depths
        for chunk in (3, 8, 64):
            got = fn(hand, obj, q, chunk=chunk)
            assert got.shape == (8,)
            np.testing.assert_allclose(got, ref, atol=1e-6)
