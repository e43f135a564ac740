"""The generic training loop: config overrides, data-parallel equality, exact resume, checkpoint round trip."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import experiments
from sdjax import config as config_lib
from sdjax import train as train_lib


def tiny_cfg(tmp_path, **over):
    o = {"train.steps": 4, "train.ckpt_every": 2, "train.log_every": 1, "train.out_dir": str(tmp_path / "run")}
    o.update(over)
    return experiments.load_config("toy2d", "tiny", o)


def test_overrides_coerce_types_and_reject_unknown_fields():
    cfg = experiments.load_config("toy2d", None, {"train.steps": "7", "model.use_position_embedding": "false",
                                                  "train.lr": "3e-3", "data.seed": "5"})
    assert cfg.train.steps == 7 and cfg.train.lr == pytest.approx(3e-3)
    assert cfg.model.use_position_embedding is False and cfg.data.seed == 5
    with pytest.raises(ValueError, match="unknown config field 'train.stepz'"):
        experiments.load_config("toy2d", None, {"train.stepz": 1})
    with pytest.raises(ValueError, match="expected an integer"):
        experiments.load_config("toy2d", None, {"train.steps": "many"})
    with pytest.raises(ValueError, match="unknown experiment"):
        experiments.get("nope")
    # to_dict / from_dict round trip
    back = config_lib.from_dict(experiments.get("toy2d").CONFIG, config_lib.to_dict(cfg))
    assert back == cfg


def _leaves_equal(a, b, atol=0.0):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    return all(np.allclose(np.asarray(x), np.asarray(y), atol=atol, rtol=0) for x, y in zip(la, lb))


def test_resume_continues_exactly(tmp_path):
    cfg = tiny_cfg(tmp_path)
    data = experiments.get("toy2d").train_data(cfg)
    full = train_lib.train(cfg, data, out_dir=tmp_path / "a", progress=False)
    half_cfg = config_lib.replace(cfg, {"train.steps": 2})
    train_lib.train(half_cfg, data, out_dir=tmp_path / "b", progress=False)
    resumed = train_lib.train(cfg, data, out_dir=tmp_path / "b", resume=True, progress=False)
    assert int(resumed.state.step) == int(full.state.step) == 4
    assert _leaves_equal(full.state.params, resumed.state.params)
    assert _leaves_equal(full.state.opt_state, resumed.state.opt_state)
    # without --resume an existing run is not overwritten silently
    with pytest.raises(FileExistsError):
        train_lib.train(cfg, data, out_dir=tmp_path / "b", progress=False)


def test_checkpoint_roundtrip_includes_scene_encoder(tmp_path):
    cfg = tiny_cfg(tmp_path)
    data = experiments.get("toy2d").train_data(cfg)
    res = train_lib.train(cfg, data, out_dir=tmp_path / "a", progress=False)
    loaded = train_lib.load_checkpoint(tmp_path / "a")
    assert loaded.step == 4 and loaded.cfg == cfg
    from sdjax.results import command_line

    assert loaded.command == command_line()  # the process's command line is kept with the checkpoint
    assert _leaves_equal(res.state.params, loaded.params)
    assert _leaves_equal(res.state.stats, loaded.stats)
    enc_keys = [k for k in loaded.params if "enc" in str(k).lower() or "scene" in str(k).lower()]
    assert enc_keys, f"no scene-encoder parameters in the checkpoint: top-level keys {list(loaded.params)}"
    # a fresh model differs, so equality above is not trivial
    _, fresh, _ = train_lib.init_state(config_lib.replace(cfg, {"train.seed": 123}))
    assert not _leaves_equal(fresh.params, loaded.params)


def test_ema_follows_its_recursion_is_saved_and_sampled_from(tmp_path):
    cfg = tiny_cfg(tmp_path, **{"train.ema_decay": 0.6})
    data = experiments.get("toy2d").train_data(cfg)
    model, state, tx = train_lib.init_state(cfg)
    assert _leaves_equal(state.ema_params, state.params)  # the average starts at the init
    step_fn = jax.jit(train_lib.make_train_step(cfg, model, tx))
    ema = jax.tree.map(np.asarray, state.ema_params)
    for i in range(3):
        state, _ = step_fn(state, train_lib.numpy_batch(data, cfg, i))
        d = min(0.6, (1 + i) / (10 + i))  # 0.1, 0.18..., 0.25: the warm-up caps the decay on early steps
        ema = jax.tree.map(lambda e, p: d * e + (1 - d) * np.asarray(p), ema, state.params)
        assert _leaves_equal(state.ema_params, ema, atol=1e-6)
    assert not _leaves_equal(state.ema_params, state.params, atol=1e-6)
    # a checkpoint keeps both; sampling takes the average unless told otherwise
    res = train_lib.train(cfg, data, out_dir=tmp_path / "a", progress=False)
    auto = train_lib.load_checkpoint(tmp_path / "a")
    raw = train_lib.load_checkpoint(tmp_path / "a", weights="raw")
    assert auto.weights == "ema" and raw.weights == "raw"
    assert _leaves_equal(auto.params, res.state.ema_params) and _leaves_equal(raw.params, res.state.params)
    # a checkpoint without the average: auto falls back to the raw weights, ema is refused
    plain = train_lib.train(tiny_cfg(tmp_path), data, out_dir=tmp_path / "b", progress=False)
    assert plain.state.ema_params is None
    assert train_lib.load_checkpoint(tmp_path / "b").weights == "raw"
    with pytest.raises(ValueError, match="no moving average"):
        train_lib.load_checkpoint(tmp_path / "b", weights="ema")
    # resuming it with the average on starts the average at the restored weights
    more = train_lib.train(config_lib.replace(cfg, {"train.steps": 5}), data, out_dir=tmp_path / "b", resume=True,
                           progress=False)
    assert int(more.state.step) == 5 and more.state.ema_params is not None


def test_loss_falls_on_toy_task(tmp_path):
    cfg = tiny_cfg(tmp_path, **{"train.steps": 80, "train.log_every": 10, "train.ckpt_every": 80})
    data = experiments.get("toy2d").train_data(cfg)
    res = train_lib.train(cfg, data, out_dir=tmp_path / "a", progress=False, save=False)
    losses = [h["loss"] for h in res.history]
    assert np.mean(losses[-2:]) < 0.8 * np.mean(losses[:2]), losses


SHARDED = textwrap.dedent(
    """
    import jax, numpy as np, experiments
    from sdjax import train as T
    assert len(jax.devices()) == 4, jax.devices()
    cfg = experiments.load_config("toy2d", "tiny", {"train.batch_size": 8})
    data = experiments.get("toy2d").train_data(cfg)
    model, state, tx = T.init_state(cfg)
    grad_fn = jax.jit(T.make_loss_and_grad(cfg, model))
    step = jax.jit(T.make_train_step(cfg, model, tx))
    out = {}
    for n in (1, 4):
        mesh = T.data_mesh(jax.devices()[:n])
        s = T.replicate(state, mesh)
        s, _ = step(s, T.shard_batch(T.numpy_batch(data, cfg, 0), mesh))  # one full step, then compare the next
        batch = T.shard_batch(T.numpy_batch(data, cfg, 1), mesh)
        assert batch["x"].sharding.num_devices == n
        loss, stats, grads = grad_fn(s, batch)
        out[n] = jax.device_get((loss, stats, grads))
    (l1, s1, g1), (l4, s4, g4) = out[1], out[4]
    gerr = max(float(np.max(np.abs(a - b))) for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g4)))
    gmax = max(float(np.max(np.abs(a))) for a in jax.tree.leaves(g1))
    serr = max([float(np.max(np.abs(a - b) / (1.0 + np.abs(a)))) for a, b in zip(jax.tree.leaves(s1), jax.tree.leaves(s4))] + [0.0])
    print("LOSS", float(l1), float(l4), "GRADERR", gerr, "GRADMAX", gmax, "STATERR", serr)
    assert abs(float(l1) - float(l4)) < 1e-5, (l1, l4)
    assert gerr < 1e-5 * max(1.0, gmax), (gerr, gmax)
    assert serr < 1e-4, serr  # BatchNorm running statistics (E[x^2]-E[x]^2 in float32): relative error
    """
)


def test_sharded_step_equals_single_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "GRADERR" in r.stdout


def test_prefetched_batches_are_the_plain_loops_batches_in_order(tmp_path):
    """Batches built ahead by host threads are exactly ``numpy_batch(data, cfg, i)`` in step order, for any number
    of threads; a consumer that stops early ends the generator cleanly; training gives the same weights."""
    cfg = tiny_cfg(tmp_path, **{"train.data_workers": 3})
    data = experiments.get("toy2d").train_data(cfg)
    want = [train_lib.numpy_batch(data, cfg, i) for i in range(2, 9)]
    for workers in (0, 1, 3):
        c = config_lib.replace(cfg, {"train.data_workers": workers})
        got = list(train_lib.prefetched_batches(data, c, 2, 9))
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert g.keys() == w.keys() and all(np.array_equal(g[k], w[k]) for k in w)
    gen = train_lib.prefetched_batches(data, cfg, 0, 1000)
    first = next(gen)
    gen.close()  # the 2 x workers batches queued ahead are dropped; nothing hangs
    assert np.array_equal(first["x"], train_lib.numpy_batch(data, cfg, 0)["x"])
    a = train_lib.train(cfg, data, out_dir=tmp_path / "threads", progress=False)
    b = train_lib.train(config_lib.replace(cfg, {"train.data_workers": 0}), data, out_dir=tmp_path / "plain",
                        progress=False)
    assert _leaves_equal(a.state.params, b.state.params)


def test_a_sampling_only_export_samples_like_its_source_and_refuses_raw_weights_and_resume(tmp_path):
    cfg = tiny_cfg(tmp_path, **{"train.ema_decay": 0.6})
    data = experiments.get("toy2d").train_data(cfg)
    train_lib.train(cfg, data, out_dir=tmp_path / "a", progress=False)
    train_lib.export_sampling_checkpoint(tmp_path / "a", tmp_path / "slim")
    src, slim = train_lib.load_checkpoint(tmp_path / "a"), train_lib.load_checkpoint(tmp_path / "slim")
    assert slim.weights == "ema" and slim.step == src.step
    assert _leaves_equal(slim.params, src.params)  # the moving average, bit for bit
    with pytest.raises(ValueError, match="sampling-only"):
        train_lib.load_checkpoint(tmp_path / "slim", weights="raw")
    with pytest.raises(ValueError, match="sampling-only"):
        train_lib.train(cfg, data, out_dir=tmp_path / "slim", resume=True, progress=False)
    train_lib.train(tiny_cfg(tmp_path), data, out_dir=tmp_path / "b", progress=False)
    with pytest.raises(ValueError, match="no moving average"):
        train_lib.export_sampling_checkpoint(tmp_path / "b", tmp_path / "slim_b")


def test_fine_tune_starts_from_the_checkpoints_sampling_weights_with_its_network(tmp_path):
    """``--init-from``: a sampling-only export seeds a fresh run; with lr 0 its weights stay the source's moving
    average; the network comes from the checkpoint, whatever the new config says."""
    cfg = tiny_cfg(tmp_path, **{"train.ema_decay": 0.6})
    data = experiments.get("toy2d").train_data(cfg)
    train_lib.train(cfg, data, out_dir=tmp_path / "a", progress=False)
    train_lib.export_sampling_checkpoint(tmp_path / "a", tmp_path / "slim")
    src = train_lib.load_checkpoint(tmp_path / "a")
    other = tiny_cfg(tmp_path, **{"train.lr": 0.0, "train.steps": 2, "model.d_model": 2 * cfg.model.d_model})
    ft_cfg, init = train_lib.fine_tune_start(tmp_path / "slim", other)
    assert ft_cfg.model == cfg.model and ft_cfg.train.steps == 2 and init.source == str(tmp_path / "slim")
    train_lib.train(ft_cfg, data, out_dir=tmp_path / "ft", progress=False, init=init)
    ft = train_lib.load_checkpoint(tmp_path / "ft", weights="raw")
    assert ft.step == 2 and _leaves_equal(ft.params, src.params)
    with pytest.raises(ValueError, match="network differs"):
        train_lib.train(other, data, out_dir=tmp_path / "bad", progress=False, init=init)
    with pytest.raises(ValueError, match="not 'grasp_multidex'"):
        train_lib.fine_tune_start(tmp_path / "slim", experiments.load_config("grasp_multidex", "demo", {}))
