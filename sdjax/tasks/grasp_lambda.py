"""Trainable guidance scale lambda(t) for grasp_multidex (paper appendix F).

The diffusion model is frozen. A :class:`sdjax.nets.GuidanceScaleMLP` maps the sinusoidal embedding of the timestep
t to lambda(t) > 0; the guided DDPM reverse process (penetration guidance, the original's mask and clip) is unrolled
end to end and the MLP is fitted by Adam on

    loss = w_pen * P(x0) + w_contact * C(x0) + w_prox * D(x0, x0_ref)

averaged over a batch of (object, random rotation) pairs, with

* P: the penetration objective the guidance itself descends: the sum over hand surface points of their depth inside
  the object (m), hand and object in the same frame;
* C (success surrogate 1, contact): the mean distance (mm) to the object surface of the ``contact_k`` hand points
  nearest to it, so that guidance cannot lower P by pulling the fingers off the object;
* D (success surrogate 2, stay near the model): the mean squared distance, in the normalised x space, between the
  guided sample and the unguided sample drawn with the same noise (the sampler's key split makes x_T and every z
  equal with and without guidance), so that the guided grasp stays a grasp the model would have produced.

Gradients flow through every denoising step (x_t depends on all earlier lambdas), through the frozen eps-net and
through the guidance gradient itself (a Hessian-vector product of the penetration objective; ``first_order=True``
holds that gradient constant, about 3x cheaper); only the MLP's parameters change. ``lambda_table`` evaluates the learned lambda at every t for plotting and for sampling with a
fixed table (``scale = lambda t: table[t]``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from sdjax import diffusion
from sdjax.nets import GuidanceScaleMLP
from sdjax.tasks import grasp as task


@dataclasses.dataclass(frozen=True)
class LambdaFitConfig:
    """Settings of :func:`fit_guidance_scale` (defaults sized for a few minutes on a 2-core CPU at T = 100)."""

    iters: int = 60  # Adam steps on the MLP
    batch: int = 16  # (object, rotation) pairs per step, fresh rotations and noise each step
    lr: float = 1e-2
    init_scale: float = 0.1  # the MLP starts at this constant lambda (the released sampler's 0.1)
    d_emb: int = 128  # timestep-embedding width fed to the MLP
    hidden: int = 64
    w_pen: float = 10.0  # weight of P (m, summed over hand points)
    w_contact: float = 0.2  # weight of C (mm)
    w_prox: float = 1.0  # weight of D (normalised units^2)
    contact_k: int = 16
    clip: float = 0.1  # clip of lambda * grad, as the original
    clip_x0: float | None = 1.0
    eval_batch: int = 32  # a fixed held-out batch on which the objective is reported before and after
    first_order: bool = False  # treat the guidance gradient as a constant (skips the Hessian-vector product)
    seed: int = 0


@dataclasses.dataclass
class LambdaFitResult:
    mlp: GuidanceScaleMLP
    table: np.ndarray  # (T,) lambda at t = 0 .. T-1
    history: list[dict]  # per step: loss and its terms on the training batch
    before: dict  # objective terms on the fixed eval batch with the initial (constant) lambda
    after: dict  # ... with the learned lambda
    unguided: dict  # ... with lambda = 0
    constants: dict  # {lambda: terms} on the fixed eval batch for the ``compare`` constants
    seconds: float


def signed_distances(objective: task.PenetrationObjective, x27: jax.Array, obj_index: jax.Array,
                     obj_rot: jax.Array) -> jax.Array:
    """(27,) de-normalised sample -> (P,) signed distance (m, negative inside) of each hand point to the object,
    evaluated as the guidance does (hand points mapped into the object frame, unless ``original_frame``)."""
    from sdjax.data.sdf import SDFGrid, sdf_value
    from sdjax.robots import hand_points

    pts, _ = hand_points(objective.kin, x27[0:3], jnp.eye(3, dtype=x27.dtype), x27[3:27])
    local = pts if objective.original_frame else pts @ obj_rot
    sdf = objective.sdf
    grid = SDFGrid(origin=jnp.asarray(sdf.origin)[obj_index], spacing=jnp.asarray(sdf.spacing)[obj_index],
                   values=jnp.asarray(sdf.values)[obj_index])
    return jax.vmap(sdf_value, in_axes=(None, 0))(grid, local)


def grasp_terms(objective: task.PenetrationObjective, contact_k: int = 16) -> Callable:
    """``terms(x0 (B, 1, 27), x_ref (B, 1, 27), cond) -> {"pen": (B,), "contact": (B,), "prox": (B,)}``."""

    def one(x, x_ref, obj_index, obj_rot):
        x27 = objective.normalizer.denormalize(x.reshape(-1)[:27])
        d = signed_distances(objective, x27, obj_index, obj_rot)
        pen = jnp.sum(jnp.maximum(-d, 0.0))
        k = min(int(contact_k), d.shape[0])
        contact = 1000.0 * jnp.mean(-jax.lax.top_k(-jnp.abs(d), k)[0])
        prox = jnp.mean((x - x_ref) ** 2)
        return {"pen": pen, "contact": contact, "prox": prox}

    def terms(x0, x_ref, cond):
        return jax.vmap(one)(x0, x_ref, cond["obj_index"], cond["obj_rot"])

    return terms


def grasp_guide(objective, scale, clip: float = 0.1) -> diffusion.Guide:
    """The grasp_multidex guide (mask: no translation / wrist; clip after scale) with a float or callable scale."""
    return diffusion.Guide(objective, scale=scale, clip=clip, clip_order="after_scale",
                           dim_mask=task.GUIDED_DIMS[None, :])


def make_mlp(cfg: LambdaFitConfig) -> GuidanceScaleMLP:
    return GuidanceScaleMLP(cfg.d_emb, cfg.hidden, init_scale=cfg.init_scale, rngs=nnx.Rngs(cfg.seed))


def lambda_table(mlp: GuidanceScaleMLP, num_steps: int) -> np.ndarray:
    """(T,) the MLP's lambda at t = 0 .. T-1 (the sampler runs t = T-1 down to 0)."""
    return np.asarray(mlp(jnp.arange(num_steps, dtype=jnp.int32)), np.float64)


def table_scale(table) -> Callable[[jax.Array], jax.Array]:
    """A jnp-traceable ``scale(t)`` reading a fixed lambda table (for ``diffusion.Guide(scale=...)``)."""
    tab = jnp.asarray(np.asarray(table, np.float32))
    return lambda t: tab[jnp.clip(t, 0, tab.shape[0] - 1)]


class FirstOrderGuide(diffusion.Guide):
    """A Guide whose gradient g = grad phi(mu) is a constant for autodiff (no Hessian-vector product); the gradient of
    a loss with respect to the scale still flows through ``w * g`` and every later denoising step."""

    def delta(self, mu, cond, t, var):
        return super().delta(jax.lax.stop_gradient(mu), cond, t, var)


def fit_guidance_scale(module: nnx.Module, schedule, objective, make_batch: Callable, cfg: LambdaFitConfig,
                       *, terms_fn: Callable | None = None, compare: tuple[float, ...] = (),
                       log: Callable | None = print) -> LambdaFitResult:
    """Fit lambda(t) with ``module`` (a SceneDiffuserNet in eval mode) frozen.

    Args:
      module: the frozen eps-model (its scene encoder encodes each batch once).
      schedule: its diffusion schedule (T = ``schedule.num_steps``).
      objective: the guidance objective phi(x, cond) (e.g. ``task.PenetrationObjective``).
      make_batch: ``make_batch(rng: np.random.Generator, n) -> (points (n, N, C), extra dict of (n, ...) arrays)``.
      cfg: :class:`LambdaFitConfig`.
      terms_fn: ``terms(x0, x_ref, cond) -> dict of (B,)`` (default :func:`grasp_terms` of ``objective``); the loss
        is ``w_pen * pen + w_contact * contact + w_prox * prox`` over the keys present.
      compare: constant lambdas whose objective on the fixed eval batch is also reported (``result.constants``).
    """
    terms_fn = terms_fn or grasp_terms(objective, cfg.contact_k)
    guide_cls = FirstOrderGuide if cfg.first_order else diffusion.Guide
    weights = {"pen": cfg.w_pen, "contact": cfg.w_contact, "prox": cfg.w_prox}
    T = schedule.num_steps
    graphdef, state = nnx.split(module)
    mlp = make_mlp(cfg)
    mgraph, mstate = nnx.split(mlp)
    tx = optax.adam(cfg.lr)
    opt_state = tx.init(mstate)
    # pass the initial state through a jit once so that the first and later steps see the same kind of arrays
    # (otherwise the second step retraces and recompiles the whole unrolled sampler)
    mstate, opt_state = jax.jit(lambda a, b: (a, b))(mstate, opt_state)

    def eps_fn(st, x_t, t, cond):
        return nnx.merge(graphdef, st)(x_t, t, cond["context"])

    def guided(st, cond, key, shape, scale):
        guide = guide_cls(objective, scale=scale, clip=cfg.clip, clip_order="after_scale",
                          dim_mask=task.GUIDED_DIMS[None, :])
        return diffusion.sample_ddpm(eps_fn, st, schedule, cond, key, shape, guides=(guide,), clip_x0=cfg.clip_x0)

    def prepare(st, points, extra, key, shape):
        cond = {"context": nnx.merge(graphdef, st).condition(points), **extra}
        x_ref = diffusion.sample_ddpm(eps_fn, st, schedule, cond, key, shape, clip_x0=cfg.clip_x0)
        return cond, jax.lax.stop_gradient(x_ref)

    def total(x0, x_ref, cond):
        terms = {k: v.mean() for k, v in terms_fn(x0, x_ref, cond).items()}
        return sum(weights[k] * v for k, v in terms.items() if k in weights), terms

    def train_loss(ms, st, cond, key, x_ref, shape):
        m = nnx.merge(mgraph, ms)
        return total(guided(st, cond, key, shape, lambda t: m(jnp.reshape(t, (1,)))[0]), x_ref, cond)

    @jax.jit
    def train_step(ms, opt, st, points, extra, key):
        shape = (points.shape[0], 1, 27)
        cond, x_ref = prepare(st, points, extra, key, shape)
        (loss, terms), g = jax.value_and_grad(train_loss, has_aux=True)(ms, st, cond, key, x_ref, shape)
        updates, opt = tx.update(g, opt, ms)
        return optax.apply_updates(ms, updates), opt, loss, terms

    @jax.jit
    def eval_table(st, table, points, extra, key):  # one compile for every fixed lambda table
        shape = (points.shape[0], 1, 27)
        cond, x_ref = prepare(st, points, extra, key, shape)
        return total(guided(st, cond, key, shape, lambda t: table[t]), x_ref, cond)

    rng = np.random.default_rng(cfg.seed)
    ev_points, ev_extra = make_batch(np.random.default_rng(10_000 + cfg.seed), cfg.eval_batch)
    ev_key = jax.random.PRNGKey(10_000 + cfg.seed)

    def evaluate(table):
        loss, terms = eval_table(state, jnp.asarray(table, jnp.float32), ev_points, ev_extra, ev_key)
        return {"loss": float(loss), **{k: float(v) for k, v in terms.items()}}

    t0 = time.perf_counter()
    before = evaluate(np.full(T, cfg.init_scale))
    unguided = evaluate(np.zeros(T))
    constants = {float(c): evaluate(np.full(T, c)) for c in compare}
    if log:
        log(f"lambda fit: eval batch {cfg.eval_batch}; unguided {unguided}; initial lambda={cfg.init_scale}: {before}")
        for c, v in constants.items():
            log(f"  constant lambda {c}: {v}")
    history = []
    key = jax.random.PRNGKey(cfg.seed)
    t_fit = time.perf_counter()
    compiled = None
    for i in range(cfg.iters):
        points, extra = make_batch(rng, cfg.batch)
        key, sub = jax.random.split(key)
        if compiled is None:  # compile once, ahead of time: a later call can never retrace silently
            compiled = train_step.lower(mstate, opt_state, state, points, extra, sub).compile()
        mstate, opt_state, loss, terms = compiled(mstate, opt_state, state, points, extra, sub)
        rec = {"iter": i + 1, "loss": float(loss), **{k: float(v) for k, v in terms.items()},
               "wall_s": time.perf_counter() - t_fit}
        if not np.isfinite(rec["loss"]):
            raise FloatingPointError(f"lambda fit: loss became {rec['loss']} at step {i + 1}; lower the lr")
        history.append(rec)
        if log and ((i + 1) % max(1, cfg.iters // 10) == 0 or i == 0):
            lam = lambda_table(nnx.merge(mgraph, mstate), T)
            log(f"  step {i + 1}/{cfg.iters}: loss {rec['loss']:.5f} (pen {rec['pen']:.4f}, contact "
                f"{rec.get('contact', float('nan')):.3f}, prox {rec.get('prox', float('nan')):.4f}); "
                f"lambda(t) in [{lam.min():.4f}, {lam.max():.4f}]; {rec['wall_s']:.1f} s")
    mlp = nnx.merge(mgraph, mstate)
    table = lambda_table(mlp, T)
    after = evaluate(table)
    seconds = time.perf_counter() - t0
    if log:
        log(f"lambda fit done in {seconds:.1f} s; eval batch objective {before['loss']:.5f} (lambda "
            f"{cfg.init_scale}) -> {after['loss']:.5f} (learned); unguided {unguided['loss']:.5f}")
    return LambdaFitResult(mlp=mlp, table=table, history=history, before=before, after=after, unguided=unguided,
                           constants=constants, seconds=seconds)


def grasp_batch_maker(object_names: list[str], num_points: int) -> tuple[Callable, Any]:
    """``make_batch(rng, n)`` drawing n (object, uniform SO(3) rotation) pairs over ``object_names``, with the
    clouds (first ``num_points`` library points, rotated) and the stacked SDF grids for the objective."""
    from scipy.spatial.transform import Rotation

    from sdjax.data import objects
    from sdjax.data.sdf import stack_sdf_grids

    objs = objects.get_objects(object_names)
    clouds = np.stack([o.points[:num_points] for o in objs]).astype(np.float32)
    sdf = stack_sdf_grids([o.sdf for o in objs])

    def make_batch(rng: np.random.Generator, n: int):
        idx = rng.integers(0, len(objs), size=n)
        R = Rotation.random(n, random_state=rng).as_matrix().astype(np.float32)
        pts = np.einsum("gij,gnj->gni", R, clouds[idx]).astype(np.float32)
        return jnp.asarray(pts), {"obj_index": jnp.asarray(idx, jnp.int32), "obj_rot": jnp.asarray(R)}

    return make_batch, sdf
