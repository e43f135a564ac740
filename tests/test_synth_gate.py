"""evals/synth_gate.py: the gate table on hand-made scores, and the script on shards it writes."""

from __future__ import annotations

import numpy as np


def test_gate_table_counts_kept_passes_and_losses():
    from synth_gate import gate_table

    score = np.arange(10.0)  # 0..9; passes at scores 0, 1, 8, 9
    ok = np.array([1, 1, 0, 0, 0, 0, 0, 0, 1, 1], bool)
    (r,) = gate_table(score, ok, quantiles=(50,))  # percentile 50 = 4.5: keeps 0..4
    assert r["kept"] == 0.5 and r["pass_rate_kept"] == 0.4
    assert r["validated_lost"] == 2 and r["validated"] == 4


def test_script_reads_shards_and_writes_json(tmp_path):
    import json

    import synth_gate

    from sdjax.synth import save_shard
    from sdjax.synth._pipeline import ObjectShard

    rng = np.random.default_rng(0)
    n = 40
    ok = np.zeros(n, bool)
    ok[:10] = True
    s = ObjectShard(name="contactdb+cube_medium", qpos=rng.normal(size=(n, 33)), energy=np.arange(n, dtype=float),
                    success_scenediffuser=ok, success_strict=np.zeros(n, bool), init_penetration=np.zeros(n),
                    strict_tested=np.zeros(n, bool), batches=1, synth_s=0.0, sim_s=0.0, settings="x")
    (tmp_path / "parts").mkdir()
    save_shard(tmp_path / "parts" / "a.npz", s)
    out = tmp_path / "gate.json"
    assert synth_gate.main(["--parts", str(tmp_path / "parts"), "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["candidates"] == n and res["pass_rate"] == 0.25
    # the passes have the 10 lowest energies: the 30 % gate (percentile 11.7) keeps rows 0..11, all 10 passes
    e30 = res["energy_gate"][0]
    assert e30["quantile"] == 30 and e30["kept"] == 12 / n and e30["validated_lost"] == 0
    assert e30["pass_rate_kept"] == 10 / 12
    assert res["penetration_gate"][0]["kept"] == 1.0  # equal penetrations: every row is at the percentile
