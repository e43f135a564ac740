"""grasp_multidex ablation grid (evals/grasp_ablation.py) and the trainable guidance scale (sdjax.tasks.grasp_lambda)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest


import grasp_ablation as ga  # noqa: E402


def test_grid_one_factor_at_a_time():
    rows = ga.build_grid("encoder,attention,T,lambda", base={"encoder": "pointnet"}, opt_lambda=1.0)
    tables = {}
    for r in rows:
        tables.setdefault(r.table, []).append(r)
    assert list(tables) == ["encoder", "attention", "T", "lambda"]
    assert [(r.encoder, r.lam) for r in tables["encoder"]] == [("pointnet", 0.0), ("pointnet", 1.0),
                                                               ("pointnet2", 0.0), ("pointnet2", 1.0)]
    assert {r.attention for r in tables["attention"]} == {"cross", "self"}
    assert all(r.encoder == "pointnet" and r.T == 100 for r in tables["attention"])
    assert [r.T for r in tables["T"]] == [30, 30, 100, 100, 500, 500, 1000, 1000]
    # the lambda axis reuses the base checkpoint: one training configuration, four scales
    assert {r.train_key for r in tables["lambda"]} == {("pointnet", "cross", 100)}
    assert [r.lam for r in tables["lambda"]] == [0.0, 0.1, 0.5, 1.0]
    assert len({r.train_key for r in rows}) == 6  # base, pointnet2, self, T30, T500, T1000
    assert len({r.eval_key for r in rows}) == 14  # shared rows are evaluated once
    assert len(ga.build_grid("encoder,lambda", max_rows=3)) == 3


def test_grid_product_and_paper_numbers():
    rows = ga.build_grid("Txlambda", values=ga.parse_values(["T=30,1000"]))
    assert [(r.T, r.lam) for r in rows] == [(30, 0.0), (30, 0.1), (30, 0.5), (30, 1.0),
                                            (1000, 0.0), (1000, 0.1), (1000, 0.5), (1000, 1.0)]
    assert ga.paper_numbers(rows[1])["success_all"] == 51.09  # A3, T = 30, lambda = 0.1
    r = ga.build_grid("attention", base={"encoder": "pointnet"}, opt_lambda=1.0)[2]
    assert (r.attention, r.lam) == ("self", 0.0) and ga.paper_numbers(r)["success_all"] == 75.94  # A2
    assert ga.paper_numbers(ga.build_grid("lambda", opt_lambda=0.3)[2]) is not None  # A3, T = 100, 0.5
    with pytest.raises(ValueError):
        ga.parse_grid("encoder,Txfoo")
    with pytest.raises(ValueError):
        ga.parse_values(["encoder=pointtransformer3"])


def test_grid_configs_and_checkpoint_names():
    (row,) = [r for r in ga.build_grid("attention,T", base={"encoder": "pointnet"}) if r.attention == "self"][:1]
    cfg = ga.train_config("demo", row.train_key, 7, "assets/grasps_small/grasps.npz")
    assert (cfg.model.encoder, cfg.model.attention, cfg.diffusion.steps) == ("pointnet", "self", 100)
    assert cfg.train.steps == 7 and cfg.data.dataset == "assets/grasps_small/grasps.npz"
    assert cfg.model.d_model == 256  # the demo preset's size is kept
    t30 = [r for r in ga.build_grid("T") if r.T == 30][0]
    cfg30 = ga.train_config(None, t30.train_key, None, None)
    assert cfg30.diffusion.steps == 30 and cfg30.model.encoder == "pointnet2" and cfg30.train.steps == 20000
    n1 = ga.run_name("demo", cfg)
    assert n1.startswith("demo_pointnet_self_T100_s7_")
    assert n1 == ga.run_name("demo", ga.train_config("demo", row.train_key, 7, "assets/grasps_small/grasps.npz",
                                                     {"train.time_limit_s": 30.0}))  # a time limit is not a config
    assert n1 != ga.run_name("demo", ga.train_config("demo", row.train_key, 7, "assets/grasps_small/grasps.npz",
                                                     {"model.n_points": 256}))


def test_lambda_fit_reduces_objective_on_tiny_frozen_model():
    from sdjax.config import DiffusionConfig, ModelConfig
    from sdjax.tasks import grasp_lambda as gl
    from sdjax.train import build_module, make_schedule

    module = build_module(ModelConfig(d_x=27, horizon=1, encoder="pointnet", d_model=64, nblocks=1, num_heads=2,
                                      dim_head=16, encoder_width=0.125, num_tokens=2, n_points=32,
                                      use_position_embedding=False), seed=0)
    module.eval()
    sched = make_schedule(DiffusionConfig(steps=8))

    def phi(x, cond):  # a toy "penetration": the guided dims above 0 (one sample, (1, 27))
        return -jnp.sum(jax.nn.relu(x[0, 5:]))

    def terms(x0, x_ref, cond):
        return {"pen": jnp.sum(jax.nn.relu(x0[:, 0, 5:]), -1), "prox": jnp.mean((x0 - x_ref) ** 2, (1, 2))}

    def make_batch(rng, n):
        return jnp.asarray(rng.normal(size=(n, 32, 3)).astype(np.float32)), {}

    cfg = gl.LambdaFitConfig(iters=10, batch=8, eval_batch=16, lr=0.3, init_scale=0.05, d_emb=16, hidden=8,
                             w_prox=0.1, clip=1.0)
    res = gl.fit_guidance_scale(module, sched, phi, make_batch, cfg, terms_fn=terms, compare=(0.5,), log=None)
    assert res.table.shape == (8,) and np.all(res.table > 0)
    assert res.after["loss"] < res.before["loss"]  # the fit lowers its objective on the held-out batch
    assert res.before["pen"] < res.unguided["pen"]  # guidance itself lowers the toy penetration
    assert not np.allclose(res.table, cfg.init_scale)  # the MLP moved away from its constant start
    assert set(res.constants) == {0.5}
    # the learned table is a valid Guide scale for the sampler
    s = gl.table_scale(res.table)
    assert float(s(jnp.int32(3))) == pytest.approx(float(res.table[3]), rel=1e-6)
