"""One generic training loop for every task.

The model (scene encoder + eps-network) is a Flax NNX module, split once into a graph definition and pure-dict
state. The train step is a pure jitted function ``step(state, batch) -> (state, metrics)`` that merges the module
inside, so the same step runs on one device or data-parallel over a ``jax.sharding.Mesh`` with a ``data`` axis
(params replicated, the batch split along axis 0; XLA inserts the gradient all-reduce).

Determinism: batch ``i`` is drawn from ``np.random.default_rng([seed, i])`` and the step key is
``fold_in(PRNGKey(seed), i)``, so ``--resume`` from a checkpoint continues exactly.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from pathlib import Path
from typing import Any, Callable, Protocol

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from sdjax import checkpoint as ckpt
from sdjax import config as config_lib
from sdjax import diffusion, nets


class TrainData(Protocol):
    def batch(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        """``x`` (B, L, D) normalised, ``points`` (B, N, C), optional ``obs_values``/``obs_mask`` (B, L, D)."""


@flax.struct.dataclass
class TrainState:
    step: jax.Array  # () int32
    params: Any  # pure dict of nnx.Param values
    stats: Any  # pure dict of nnx.BatchStat values (BatchNorm running statistics)
    opt_state: Any
    ema_params: Any = None  # the weights' moving average (``TrainConfig.ema_decay`` > 0), else None


@dataclasses.dataclass(frozen=True)
class Model:
    """A built model in functional form: ``graphdef`` + templates to merge pure-dict state back into a module."""

    graphdef: Any
    params_template: Any  # nnx.State
    stats_template: Any
    rng_state: Any

    def module(self, params: Any, stats: Any) -> nnx.Module:
        p = jax.tree.map(lambda x: x, self.params_template)
        nnx.replace_by_pure_dict(p, params)
        s = jax.tree.map(lambda x: x, self.stats_template)
        nnx.replace_by_pure_dict(s, stats)
        r = jax.tree.map(lambda x: x, self.rng_state)  # fresh Variables, so they may be mutated under this trace
        return nnx.merge(self.graphdef, p, s, r)


def encoder_kwargs(mcfg: config_lib.ModelConfig) -> dict:
    """Scene-encoder arguments of ``mcfg`` (``encoder_width`` scales the reference widths; 1.0 = reference)."""
    w = mcfg.encoder_width
    if mcfg.encoder == "pointnet2":
        return {"num_points": mcfg.n_points, "width_mult": w}
    if mcfg.encoder == "pointnet":
        kw = {"num_tokens": mcfg.num_tokens}
        if w != 1.0:
            kw.update(widths=(max(8, int(64 * w)), max(8, int(128 * w))), token_hidden=max(16, int(4 * mcfg.d_model * w)))
        return kw
    if mcfg.encoder == "pointtransformer":
        if w == 1.0:
            return {}
        return {"planes": tuple(max(8, 8 * round(p * w / 8)) for p in (32, 64, 128, 256, 512))}
    raise ValueError(f"model.encoder: expected pointnet2, pointnet or pointtransformer, got {mcfg.encoder!r}")


def build_module(mcfg: config_lib.ModelConfig, seed: int = 0) -> nnx.Module:
    """The scene-conditioned diffusion network described by ``mcfg``."""
    return nets.build_model(
        mcfg.d_x,
        encoder=mcfg.encoder,
        attention=mcfg.attention,
        use_position_embedding=mcfg.use_position_embedding,
        c_in=mcfg.c_in,
        d_model=mcfg.d_model,
        nblocks=mcfg.nblocks,
        num_heads=mcfg.num_heads,
        dim_head=mcfg.dim_head,
        dropout=mcfg.dropout,
        encoder_kwargs=encoder_kwargs(mcfg),
        rngs=nnx.Rngs(seed, dropout=seed + 1),
    )


def split_module(module: nnx.Module) -> tuple[Model, Any, Any]:
    graphdef, params, stats, rest = nnx.split(module, nnx.Param, nnx.BatchStat, ...)
    model = Model(graphdef, params, stats, rest)
    return model, params.to_pure_dict(), stats.to_pure_dict()


def make_schedule(dcfg: config_lib.DiffusionConfig):
    return diffusion.make_schedule(dcfg.schedule, dcfg.steps, beta_start=dcfg.beta_start, beta_end=dcfg.beta_end)


def observation_from_batch(batch: dict[str, Any]):
    if "obs_mask" not in batch:
        return None
    return diffusion.Observation(values=batch["obs_values"], mask=batch["obs_mask"])


def make_optimizer(tcfg: config_lib.TrainConfig) -> optax.GradientTransformation:
    tx = optax.adam(tcfg.lr)
    if tcfg.grad_clip > 0:
        tx = optax.chain(optax.clip_by_global_norm(tcfg.grad_clip), tx)
    return tx


def make_loss_and_grad(cfg: config_lib.ExperimentConfig, model: Model) -> Callable:
    """The pure ``(state, batch) -> (loss, new_batch_stats, grads)`` of one training step (not jitted)."""
    sched = make_schedule(cfg.diffusion)
    base_key = jax.random.PRNGKey(cfg.train.seed)

    def loss_and_grad(state: TrainState, batch: dict[str, jax.Array]):
        key = jax.random.fold_in(base_key, state.step)
        k_loss, k_drop = jax.random.split(key)

        def loss_fn(params):
            module = model.module(params, state.stats)
            module.train()
            nnx.reseed(module, dropout=k_drop)
            context = module.condition(batch["points"])

            def eps_fn(_, x_t, t, ctx):
                return module(x_t, t, ctx, deterministic=False)

            loss = diffusion.diffusion_loss(
                eps_fn, None, sched, batch["x"], context, k_loss,
                loss=cfg.diffusion.loss, t_sampling=cfg.diffusion.t_sampling, obs=observation_from_batch(batch),
            )
            _, _, new_stats, _ = nnx.split(module, nnx.Param, nnx.BatchStat, ...)
            return loss, new_stats.to_pure_dict()

        (loss, new_stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        return loss, new_stats, grads

    return loss_and_grad


def ema_decay_at(decay: float, step: jax.Array) -> jax.Array:
    """The moving average's decay for the update made at ``step`` (0-based): ``min(decay, (1 + step) / (10 + step))``."""
    s = jnp.asarray(step, jnp.float32)
    return jnp.minimum(decay, (1.0 + s) / (10.0 + s))


def make_train_step(cfg: config_lib.ExperimentConfig, model: Model, tx: optax.GradientTransformation) -> Callable:
    """The pure step ``(state, batch) -> (state, metrics)`` (not yet jitted). With ``cfg.train.ema_decay`` > 0 the
    step also updates ``ema_params <- d * ema_params + (1 - d) * params`` with the new params, d = ``ema_decay_at``."""
    loss_and_grad = make_loss_and_grad(cfg, model)
    decay = cfg.train.ema_decay

    def step_fn(state: TrainState, batch: dict[str, jax.Array]):
        loss, new_stats, grads = loss_and_grad(state, batch)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        ema = state.ema_params
        if decay > 0:
            d = ema_decay_at(decay, state.step)
            ema = jax.tree.map(lambda e, p: d * e + (1.0 - d) * p, ema, params)
        new_state = TrainState(step=state.step + 1, params=params, stats=new_stats, opt_state=opt_state,
                               ema_params=ema)
        return new_state, {"loss": loss, "grad_norm": optax.global_norm(grads)}

    return step_fn


def data_mesh(devices: list | None = None) -> Mesh:
    devices = jax.devices() if devices is None else devices
    return Mesh(np.asarray(devices), ("data",))


def shard_batch(batch: dict[str, np.ndarray], mesh: Mesh) -> dict[str, jax.Array]:
    n = mesh.devices.size
    sharding = NamedSharding(mesh, P("data"))
    out = {}
    for k, v in batch.items():
        v = np.asarray(v)
        if v.shape[0] % n:
            raise ValueError(f"batch size {v.shape[0]} is not divisible by the {n} devices of the data mesh")
        out[k] = jax.device_put(v, sharding)
    return out


def replicate(tree: Any, mesh: Mesh) -> Any:
    return jax.device_put(tree, NamedSharding(mesh, P()))


def init_state(cfg: config_lib.ExperimentConfig) -> tuple[Model, TrainState, optax.GradientTransformation]:
    module = build_module(cfg.model, seed=cfg.train.seed)
    model, params, stats = split_module(module)
    tx = make_optimizer(cfg.train)
    ema = jax.tree.map(jnp.array, params) if cfg.train.ema_decay > 0 else None
    state = TrainState(step=jnp.zeros((), jnp.int32), params=params, stats=stats, opt_state=tx.init(params),
                       ema_params=ema)
    return model, state, tx


def _restore_for_resume(out: Path, state: TrainState) -> TrainState:
    """The latest checkpoint in ``out`` as ``state``'s structure. A checkpoint written without the weights' moving
    average, resumed with ``train.ema_decay`` > 0, starts the average at its restored weights."""
    if state.ema_params is None:
        return ckpt.restore(out, state)[1]
    try:
        return ckpt.restore(out, state)[1]
    except ValueError:
        restored = ckpt.restore(out, state.replace(ema_params=None))[1]
        return restored.replace(ema_params=jax.tree.map(jnp.array, restored.params))


def numpy_batch(data: TrainData, cfg: config_lib.ExperimentConfig, step: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng([cfg.train.seed, step])
    batch = data.batch(rng, cfg.train.batch_size)
    for k in ("x", "points"):
        if k not in batch:
            raise ValueError(f"TrainData.batch must return {k!r}; got keys {sorted(batch)}")
    return {k: np.asarray(v, np.bool_ if k == "obs_mask" else np.float32) for k, v in batch.items()
            if isinstance(v, np.ndarray) or np.isscalar(v)}


def prefetched_batches(data: TrainData, cfg: config_lib.ExperimentConfig, start: int, stop: int):
    """Yield ``numpy_batch(data, cfg, i)`` for i in [start, stop) in order, built ahead by ``cfg.train.data_workers``
    host threads (NumPy releases the GIL in its array loops, so they run side by side). Each batch depends only on
    (seed, i), so the batches are those of the plain loop. At most 2 x workers batches wait in memory."""
    workers = int(cfg.train.data_workers)
    if workers <= 0:
        for i in range(start, stop):
            yield numpy_batch(data, cfg, i)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="sdjax-batch") as pool:
        pending: deque = deque()
        nxt = start
        try:
            while nxt < stop or pending:
                while nxt < stop and len(pending) < 2 * workers:
                    pending.append(pool.submit(numpy_batch, data, cfg, nxt))
                    nxt += 1
                yield pending.popleft().result()
        finally:  # the consumer stopped early (time limit, error): drop the batches not yet started
            for f in pending:
                f.cancel()


@dataclasses.dataclass
class TrainResult:
    model: Model
    state: TrainState
    out_dir: Path
    history: list[dict]


def train(
    cfg: config_lib.ExperimentConfig,
    data: TrainData,
    *,
    out_dir: str | Path | None = None,
    resume: bool = False,
    devices: list | None = None,
    progress: bool = True,
    save: bool = True,
    init: "LoadedModel | None" = None,
) -> TrainResult:
    """Train ``cfg`` on ``data`` for ``cfg.train.steps`` steps, checkpointing into ``out_dir``.

    With ``resume`` and an existing checkpoint, training continues from its step with identical results to an
    uninterrupted run. The metrics log is ``out_dir/metrics.jsonl`` (one JSON object per logged step).

    ``init`` (a ``LoadedModel``, see ``fine_tune_start``): a fresh run starts from its weights (its moving average,
    where it sampled with one) instead of a random initialisation, with a new optimizer state at step 0; ignored when
    ``resume`` finds a checkpoint in ``out_dir`` (a resumed fine-tune continues from its own checkpoint).
    """
    out = Path(out_dir or cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model, state, tx = init_state(cfg)
    mgr = ckpt.manager(out, keep=cfg.train.keep_checkpoints) if save else None
    from sdjax.results import command_line

    cfg_dict = {"experiment": cfg.name, "config": config_lib.to_dict(cfg), "command": command_line()}
    if hasattr(data, "metadata"):  # e.g. normalisation bounds derived from the training set
        cfg_dict["data_meta"] = data.metadata()
    if init is not None:
        if config_lib.to_dict(init.cfg.model) != config_lib.to_dict(cfg.model):
            raise ValueError("init: the checkpoint's network differs from cfg.model; build cfg with fine_tune_start")
        p = jax.tree.map(jnp.array, init.params)
        state = state.replace(params=p, stats=jax.tree.map(jnp.array, init.stats), opt_state=tx.init(p),
                              ema_params=jax.tree.map(jnp.array, p) if state.ema_params is not None else None)
        cfg_dict["init_from"] = {"path": init.source, "step": int(init.step),
                                 "weights": init.weights}
    if resume and mgr is not None and mgr.latest_step() is not None:
        if ckpt.read_config(out).get("sampling_only"):
            raise ValueError(f"{out} is a sampling-only checkpoint (export_sampling_checkpoint: its raw weights and "
                             "optimizer state are zeros); resume from the checkpoint it was exported from")
        state = jax.tree.map(jnp.asarray, _restore_for_resume(out, state))
    elif mgr is not None and mgr.latest_step() is not None and not resume:
        raise FileExistsError(f"{out} already holds checkpoints; pass --resume to continue or choose another --out")

    mesh = data_mesh(devices)
    state = replicate(state, mesh)
    step_fn = jax.jit(make_train_step(cfg, model, tx), donate_argnums=(0,))
    start = int(state.step)
    history: list[dict] = []
    log_path = out / "metrics.jsonl"
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.train.steps, initial=start, desc=f"train {cfg.name}", unit="step", dynamic_ncols=True)
    t_last, n_last = time.perf_counter(), start
    t_start = t_last
    with open(log_path, "a") as log:
        batches = prefetched_batches(data, cfg, start, cfg.train.steps)
        for i in range(start, cfg.train.steps):
            batch = shard_batch(next(batches), mesh)
            state, metrics = step_fn(state, batch)
            done = i + 1
            if done % cfg.train.log_every == 0 or done == cfg.train.steps:
                loss = float(metrics["loss"])
                if not np.isfinite(loss):
                    raise FloatingPointError(f"loss became {loss} at step {done}; lower --train.lr or check the data")
                now = time.perf_counter()
                sps = (done - n_last) * cfg.train.batch_size / max(now - t_last, 1e-9)
                t_last, n_last = now, done
                rec = {"step": done, "loss": loss, "grad_norm": float(metrics["grad_norm"]), "samples_per_s": sps}
                history.append(rec)
                log.write(json.dumps(rec) + "\n")
                log.flush()
                if bar is not None:
                    bar.set_postfix(loss=f"{loss:.4f}", samples_s=f"{sps:.0f}")
            if bar is not None:
                bar.update(1)
            out_of_time = cfg.train.time_limit_s > 0 and time.perf_counter() - t_start > cfg.train.time_limit_s
            if mgr is not None and (done % cfg.train.ckpt_every == 0 or done == cfg.train.steps or out_of_time):
                ckpt.save(mgr, done, jax.device_get(state), cfg_dict)
            if out_of_time:
                if bar is not None:
                    bar.write(f"time limit of {cfg.train.time_limit_s:.0f} s reached at step {done}; "
                              "checkpointed (continue with --resume)")
                break
        batches.close()
    if bar is not None:
        bar.close()
    return TrainResult(model=model, state=state, out_dir=out, history=history)


@dataclasses.dataclass(frozen=True)
class LoadedModel:
    """A trained model ready for sampling: ``module`` in eval mode, plus its config and diffusion schedule."""

    cfg: config_lib.ExperimentConfig
    model: Model
    params: Any
    stats: Any
    step: int
    meta: dict = dataclasses.field(default_factory=dict)  # the TrainData's metadata() saved with the checkpoint
    command: str = ""  # the command line that trained it ("" for checkpoints written before it was saved)
    trained_data: Any = None  # the data config it was trained with, where sdjax-eval overrode ``data.*`` (else cfg.data)
    weights: str = "raw"  # "ema" when ``params`` are the moving average of the training weights
    source: str = ""  # the checkpoint folder, where fine_tune_start loaded it

    def module(self) -> nnx.Module:
        m = self.model.module(self.params, self.stats)
        m.eval()
        return m

    @property
    def schedule(self):
        return make_schedule(self.cfg.diffusion)


def with_legacy_defaults(saved: dict, legacy: dict[str, Any]) -> dict:
    """A checkpoint's saved config with the fields it lacks set to what a run before they existed did.

    ``legacy``: dotted field -> value (an experiment's ``LEGACY_DEFAULTS``), for fields added after checkpoints were
    written whose new default differs from the old behaviour; fields the checkpoint has are kept.
    """
    out = copy.deepcopy(saved)
    for key, value in legacy.items():
        *parents, leaf = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
        node.setdefault(leaf, value)
    return out


def checkpoint_config(meta: dict) -> config_lib.ExperimentConfig:
    """The experiment config a checkpoint was trained with (``ckpt.read_config`` output), fields added since it was
    saved set to their ``LEGACY_DEFAULTS``."""
    import experiments

    mod = experiments.get(meta["experiment"])
    return config_lib.from_dict(mod.CONFIG, with_legacy_defaults(meta["config"], getattr(mod, "LEGACY_DEFAULTS", {})))


def export_sampling_checkpoint(src: str | Path, dst: str | Path, step: int | None = None) -> Path:
    """Write a copy of a checkpoint that samples exactly as its moving-average weights do, at about a quarter of
    its size: the raw weights and the optimizer state are zeroed (zeros compress to almost nothing in orbax's
    store), the moving average, the config and the step are kept, and the config is marked ``sampling_only``, so
    ``load_checkpoint(..., weights="raw")`` and ``train(..., resume=True)`` refuse it. For carrying a trained model
    to another machine (a device call carries 64 MiB); returns ``dst``.
    """
    meta = ckpt.read_config(src, step)
    _, state, _ = init_state(checkpoint_config(meta))
    got, restored = ckpt.restore(src, state, step)
    if restored.ema_params is None:
        raise ValueError(f"{src} step {got} has no moving average of its weights (train.ema_decay = 0); a "
                         "sampling-only copy would lose the weights it samples with")
    zero = lambda tree: jax.tree.map(jnp.zeros_like, tree)  # noqa: E731
    slim = restored.replace(params=zero(restored.params), opt_state=zero(restored.opt_state))
    dst = Path(dst)
    ckpt.save(ckpt.manager(dst, keep=1), got, slim, {**meta, "sampling_only": True, "exported_from": str(src)})
    return dst


def fine_tune_start(src: str | Path, cfg: config_lib.ExperimentConfig
                    ) -> tuple[config_lib.ExperimentConfig, LoadedModel]:
    """What ``train(..., init=...)`` starts a fine-tune from: ``cfg`` with the network (``model``) and diffusion
    settings of the checkpoint in ``src`` (they define the weights), and that checkpoint loaded with the weights it
    samples with (``load_checkpoint(src)``; a sampling-only export works). The training, data and output settings
    stay ``cfg``'s. Raises ValueError when ``src`` holds another experiment."""
    loaded = load_checkpoint(src)
    if loaded.cfg.name != cfg.name:
        raise ValueError(f"--init-from {src} holds a {loaded.cfg.name!r} model, not {cfg.name!r}")
    loaded = dataclasses.replace(loaded, source=str(src))
    return dataclasses.replace(cfg, model=loaded.cfg.model, diffusion=loaded.cfg.diffusion), loaded


def load_checkpoint(out_dir: str | Path, step: int | None = None, *, weights: str = "auto") -> LoadedModel:
    """Rebuild the model from the checkpoint's own config and restore every weight (encoder included).

    ``weights``: "auto" samples with the moving average where the checkpoint has one (trained with
    ``--train.ema_decay`` > 0), else the raw weights; "ema" requires the average; "raw" takes the raw weights.
    """
    if weights not in ("auto", "ema", "raw"):
        raise ValueError(f"weights: expected auto, ema or raw, got {weights!r}")
    meta = ckpt.read_config(out_dir, step)
    cfg = checkpoint_config(meta)
    model, state, _ = init_state(cfg)
    got_step, restored = ckpt.restore(out_dir, state, step)
    has_ema = restored.ema_params is not None
    if weights == "ema" and not has_ema:
        raise ValueError(f"{out_dir} step {got_step} has no moving average of its weights (trained with "
                         "train.ema_decay = 0); evaluate its raw weights (weights 'raw' or 'auto')")
    if meta.get("sampling_only") and weights == "raw":
        raise ValueError(f"{out_dir} is a sampling-only checkpoint: it keeps the moving average of the weights, "
                         "not the raw weights; sample with weights 'ema' or 'auto'")
    use_ema = has_ema and weights != "raw"
    return LoadedModel(cfg=cfg, model=model, params=restored.ema_params if use_ema else restored.params,
                       stats=restored.stats, step=got_step, meta=meta.get("data_meta", {}),
                       command=meta.get("command", ""), weights="ema" if use_ema else "raw")
