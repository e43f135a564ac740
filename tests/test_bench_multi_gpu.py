"""evals/bench_multi_gpu.py on 2 forced host CPU devices: sharded training loss equals the one-device loss, rows are
labelled as a CPU forced-host-device run (never as GPU numbers), and (slow) sharded MJX verdicts equal one-device."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "evals" / "bench_multi_gpu.py"
TINY = ["--preset", "demo", "--set", "model.d_model=64", "--set", "model.num_heads=2", "--set", "model.dim_head=32",
        "--set", "model.n_points=64", "--set", "train.lr=1e-4"]


def _run(args, tmp_path, timeout):
    out = tmp_path / "bench_multi_gpu.json"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, str(SCRIPT), "--gpus", "1,2", "--out", str(out), *args], env=env,
                       capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    return json.loads(out.read_text()), r.stdout


def _check_labels(rows):
    assert [r["gpus"] for r in rows] == [1, 2]
    for r in rows:
        assert "cpu" in r["machine"] and "forced host devices" in r["machine"], r["machine"]
        assert r["platform"] == "cpu" and r["forced_host_devices"] is True
        assert r["command"] and r["date"]


def test_sharded_training_loss_equals_single_device(tmp_path):
    # --check-precision default: CPU float32 matmuls are exact, and the check reuses the timed 2-device program
    res, stdout = _run([*TINY, "--skip-eval", "--per-device-batch", "2", "--check-batch", "4", "--steps", "2",
                        "--warmup-steps", "1", "--check-steps", "2", "--check-precision", "default"], tmp_path,
                       timeout=300)
    rows = res["rows"]
    _check_labels(rows)
    one, two = rows
    for r in rows:
        assert r["train_samples_per_s"] > 0
        assert r["train_global_batch"] == 2 * r["gpus"]
    assert one["train_efficiency"] == pytest.approx(1.0)
    assert two["train_efficiency"] == pytest.approx(two["train_samples_per_s"] / (2 * one["train_samples_per_s"]))
    eq = two["equality"]["train"]
    assert eq["check_steps"] == 2 and eq["check_batch"] == 4
    # step 1 starts from the identical state: only float32 BatchNorm statistics reduce in another order (measured
    # about 2e-6), so a sharding error shows here; after step 2 Adam's +-lr moves on rounding-level gradients add
    # to it (measured 7e-6 .. 2e-5 with jax 0.11, 1.8e-4 with jax 0.12.1: one parameter a whole lr step apart)
    assert len(eq["losses_single"]) == len(eq["losses_sharded"]) == 2
    assert eq["first_loss_abs_diff"] < 1e-5, eq
    assert abs(eq["loss_sharded"] - eq["loss_single"]) < 1e-3 * max(1.0, abs(eq["loss_single"])), eq
    assert eq["loss_equal"] is True and eq["loss_tol"] == 1e-3
    assert eq["params_max_abs_diff"] <= 3 * 1e-4 * eq["check_steps"], eq  # at most a few Adam steps of lr 1e-4
    assert "eval_grasp_tests_per_s" not in two
    assert res["runs"][-1]["model_params"] > 0


@pytest.mark.slow
@pytest.mark.mjx
def test_sharded_mjx_verdicts_equal_single_device(tmp_path):
    """Two MJX compilations of the hand scene (1 and 2 devices): minutes on a 2-core CPU."""
    res, _ = _run(["--skip-train", "--eval-per-device", "2", "--settle-frames", "10", "--phase-frames", "5"],
                  tmp_path, timeout=900)
    rows = res["rows"]
    _check_labels(rows)
    for r in rows:
        assert r["eval_batch"] == 2 * r["gpus"] and r["eval_grasp_tests_per_s"] > 0
        assert r["equality"]["eval"]["verdicts_identical"] is True, r["equality"]
    assert rows[1]["eval_efficiency"] == pytest.approx(rows[1]["eval_grasp_tests_per_s"]
                                                       / (2 * rows[0]["eval_grasp_tests_per_s"]))
