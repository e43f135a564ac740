"""Closed-loop Franka execution in MJX: one world per test case, each in its own scene, batched and jitted.

Protocol (SceneDiffuser's FK2Plan evaluation, sec. 5.3 of the reference, with its batch bug fixed):
  * PD position control: position actuators kp = 100 and joint damping 100, armature 0.01, gravity off,
    dt = 1/60 s, ``implicitfast`` integrator;
  * each planning step j = 1..max_steps: ``plan_fn`` samples a plan (B, L, 7) in normalised joints from the current
    state; frame ``frame`` (10) becomes the PD target; ``substeps`` (3) physics steps run. With ``target_lag``
    (the original's order: simulate, then set the target) the first substep still uses the previous target;
  * success: ||q - q_goal||_2 < ``tol`` (0.2 rad); the arrival step is recorded and the world is frozen; failures
    count ``max_steps``;
  * collisions are counted (the original did not): a world is marked collided if any arm sphere penetrates its own
    scene's geoms (sphere model, link0 excluded) after any substep. Each collision is attributed: the planning step
    of the first contact, and the clearance of the plan being tracked then (frames 1..``frame``; negative: the plan
    itself passed through the scene, positive: the PD execution left a collision-free plan).
Scene handling: contacts are disabled in the MJX model, so obstacles do not push the arm; every world's scene enters
through the per-world collision arrays (``tabletop.scene_arrays``), so a batch may mix scenes freely. The loop is a
``lax.while_loop`` that stops when every world has arrived or at ``max_steps``;
:func:`rollout_compacting` runs it in segments and drops the finished worlds between them.

PhysX's 1 rad/s joint-velocity limit of the original has no MJX equivalent and is omitted.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from sdjax.data import tabletop as tt
from sdjax.robots import franka


def make_mjx_model(model: franka.FrankaModel, *, kp: float = 100.0, kd: float = 100.0, dt: float = 1.0 / 60.0):
    """(C MuJoCo model, MJX model) of the Panda with PD position actuators, gravity off, contacts off."""
    m = mujoco.MjModel.from_xml_string(franka.panda_mjcf(model, kp=kp, kd=kd, timestep=dt, contacts=False))
    return m, mjx.put_model(m)


def _bcast(mask, leaf):
    return mask.reshape(mask.shape + (1,) * (leaf.ndim - mask.ndim))


_STATIC = ("plan_fn", "max_steps", "substeps", "frame", "target_lag")


def init_carry(mx: mjx.Model, model: franka.FrankaModel, q0: jax.Array, q_goal: jax.Array, geoms: dict,
               key: jax.Array, *, max_steps: int = 300, tol: float = 0.2) -> dict:
    """The loop state of B worlds at rest at ``q0``: MJX data, PD target, per-world flags and records (each
    with a leading B axis), plus the scalars ``j`` (planning steps run) and ``key``."""
    B = q0.shape[0]
    d0 = jax.vmap(lambda q: mjx.make_data(mx).replace(qpos=q, ctrl=q))(q0)
    d0 = jax.vmap(lambda d: mjx.forward(mx, d))(d0)
    done0 = jnp.linalg.norm(q0 - q_goal, axis=-1) < tol
    return dict(
        j=jnp.int32(0), d=d0, target=q0, done=done0, steps=jnp.where(done0, 0, max_steps).astype(jnp.int32),
        collided=jnp.zeros(B, bool), min_clear=jax.vmap(_clearance_fn(model))(geoms, q0), key=key,
        first_coll=jnp.full(B, -1, jnp.int32), plan_clear=jnp.full(B, jnp.inf, q0.dtype),
    )


def _clearance_fn(model: franka.FrankaModel):
    """clearance(geoms, q (7,)) -> minimum arm-sphere clearance (m) to one world's scene (link0 excluded)."""
    mask = model.sphere_link > 0
    radii = jnp.asarray(model.sphere_radius, jnp.float32)

    def clearance(g, q):
        c = franka.sphere_centers(model, q)
        return jnp.min(jnp.where(mask, tt.sphere_clearance(g, c, radii), jnp.inf))

    return clearance


def advance(mx, model, plan_fn, plan_state, carry: dict, q_goal, geoms, until, *, substeps: int = 3,
            frame: int = 10, tol: float = 0.2, target_lag: bool = True) -> dict:
    """Run planning steps on ``carry`` until ``carry["j"] == until`` (a traced int32, so one program serves every
    segment length) or every world is done. Pure; jit it with ``plan_fn``, ``substeps``, ``frame``, ``target_lag``
    static (:func:`rollout` does; :func:`rollout_compacting` calls it segment by segment)."""
    clearance = _clearance_fn(model)
    clear_b = jax.vmap(clearance)
    step_b = jax.vmap(mjx.step, in_axes=(None, 0))
    goal_n = franka.normalize_joints(q_goal)
    lo, hi = jnp.asarray(model.lower, q_goal.dtype), jnp.asarray(model.upper, q_goal.dtype)
    plan_clear_b = jax.vmap(lambda g, qs: jnp.min(jax.vmap(lambda q: clearance(g, q))(qs)))

    def cond(c):
        return (c["j"] < until) & ~jnp.all(c["done"])

    def body(c):
        key, k = jax.random.split(c["key"])
        q = c["d"].qpos
        plan = plan_fn(plan_state, franka.normalize_joints(q), goal_n, k)
        tracked = jnp.clip(franka.denormalize_joints(plan[:, 1 : frame + 1]), lo, hi)  # (B, frame, 7)
        new_target = tracked[:, -1]
        d, coll, mc = c["d"], c["collided"], c["min_clear"]
        for s in range(substeps):
            tgt = c["target"] if (target_lag and s == 0) else new_target
            dn = step_b(mx, d.replace(ctrl=tgt))
            d = jax.tree.map(lambda a, b: jnp.where(_bcast(c["done"], a), a, b), d, dn)
            cl = clear_b(geoms, d.qpos)
            coll = coll | ((cl < 0) & ~c["done"])
            mc = jnp.minimum(mc, cl)
        dist = jnp.linalg.norm(d.qpos - q_goal, axis=-1)
        arrived = (dist < tol) & ~c["done"]
        first = coll & ~c["collided"]
        # the tracked frames' clearance is needed only at a first contact: skip it on the (usual) steps without one
        pc = jax.lax.cond(jnp.any(first), lambda: jnp.where(first, plan_clear_b(geoms, tracked), c["plan_clear"]),
                          lambda: c["plan_clear"])
        return dict(
            j=c["j"] + 1, d=d, target=jnp.where(c["done"][:, None], c["target"], new_target),
            done=c["done"] | arrived, steps=jnp.where(arrived, c["j"] + 1, c["steps"]), collided=coll,
            min_clear=mc, key=key, first_coll=jnp.where(first, c["j"] + 1, c["first_coll"]), plan_clear=pc,
        )

    return jax.lax.while_loop(cond, body, carry)


def finish(carry: dict, q_goal) -> dict:
    """The per-world results of a loop state (see :func:`rollout`)."""
    q = carry["d"].qpos
    return dict(
        success=carry["done"], steps=carry["steps"], collided=carry["collided"], min_clearance=carry["min_clear"],
        final_dist=jnp.linalg.norm(q - q_goal, axis=-1), q=q, n_steps=carry["j"],
        first_collision_step=carry["first_coll"], plan_clearance_at_collision=carry["plan_clear"],
    )


@functools.partial(jax.jit, static_argnames=_STATIC)
def rollout(
    mx: mjx.Model,
    model: franka.FrankaModel,
    plan_fn,
    plan_state,
    q0: jax.Array,
    q_goal: jax.Array,
    geoms: dict,
    key: jax.Array,
    *,
    max_steps: int = 300,
    substeps: int = 3,
    frame: int = 10,
    tol: float = 0.2,
    target_lag: bool = True,
) -> dict:
    """Run B closed-loop episodes at once, as one XLA program.

    Args:
      mx: MJX model from :func:`make_mjx_model`.
      plan_fn: static ``plan_fn(plan_state, x_now (B, 7), goal (B, 7), key) -> (B, L, 7)``; x_now and goal are
        normalised joints (``franka.normalize_joints``). Encode the scene once before the episode and pass the
        tokens in ``plan_state``.
      q0, q_goal: (B, 7) start and goal joints (rad).
      geoms: per-world scene arrays, each with a leading B axis (``tabletop.stack_scene_arrays``).
    Returns:
      dict of (B,) arrays: success (bool), steps (int32; max_steps for failures), collided (bool), min_clearance
      (m), final_dist (rad), first_collision_step (int32, -1 if none), plan_clearance_at_collision (m, inf if
      none; the tracked plan frames' clearance at the first contact); plus q (B, 7) final joints and n_steps
      (scalar) planning steps run.
    """
    carry = init_carry(mx, model, q0, q_goal, geoms, key, max_steps=max_steps, tol=tol)
    carry = advance(mx, model, plan_fn, plan_state, carry, q_goal, geoms, jnp.int32(max_steps), substeps=substeps,
                    frame=frame, tol=tol, target_lag=target_lag)
    return finish(carry, q_goal)


def bucket_sizes(b: int, factor: int = 4, min_batch: int = 64) -> list[int]:
    """The batch sizes a compacting rollout of ``b`` worlds may shrink to: b, ceil(b / factor), ... down to
    ``min_batch`` (never below it, never above b)."""
    if factor < 2:
        return [b]
    sizes, s = [b], b
    while s > min_batch:
        s = max(min_batch, -(-s // factor))
        if s < sizes[-1]:
            sizes.append(s)
    return sizes


def rollout_compacting(mx, model, plan_fn, shared, per_world, q0, q_goal, geoms, key, *, max_steps: int = 300,
                       segment: int = 25, factor: int = 4, min_batch: int = 64, substeps: int = 3, frame: int = 10,
                       tol: float = 0.2, target_lag: bool = True, precompile: bool = False,
                       timings: dict | None = None) -> dict:
    """:func:`rollout` in segments of ``segment`` planning steps that drops the finished worlds between segments.

    A batched rollout pays for every world until the last one arrives (or ``max_steps``): with one hard case
    left, all B worlds keep planning. Here, after each segment, when the worlds still running fit a smaller size
    of :func:`bucket_sizes` (b, b/``factor``, ..., ``min_batch``), they are gathered into a batch of that size
    (padded with frozen copies) and the loop goes on there. Each size is compiled once (``timings["compile_s"]``
    adds the compilations, ``timings["compiles"]`` counts them by program; ``timings["run_s"]`` the segments,
    host gathers included; ``timings["sizes"]`` lists (size, steps run at that size)). Per-world dynamics are
    the same as :func:`rollout`'s; only the random draws of a stochastic planner differ, because the batch they
    are drawn for changes.

    Args:
      plan_fn: static ``plan_fn((shared, per_world), x_now, goal, key) -> (B, L, 7)``.
      shared: a pytree every world shares (network parameters). per_world: a pytree whose leaves have a leading
        B axis (scene tokens, scene arrays), gathered with the worlds; None for none.
      precompile: compile the segment program of every size of :func:`bucket_sizes` right after the initial
        state, in parallel threads (XLA compiles without holding the GIL; sizes the rollout never reaches are
        compiled too). Off by default: on the 2-core CPU two sizes took 91.7 s side by side against 44.4 s for
        the one size the loop reached (docs/results/arm_precompile_cpu/); a many-core GPU host is not measured
        yet. False compiles each size when the batch first shrinks to it.
      The rest as :func:`rollout`.
    Returns:
      :func:`rollout`'s dict as numpy arrays, in the order of ``q0``; ``n_steps`` is the planning steps run.
    """
    import time

    B = int(q0.shape[0])
    sizes = bucket_sizes(B, factor, min_batch)
    kw = dict(substeps=substeps, frame=frame, tol=tol, target_lag=target_lag)
    adv = jax.jit(lambda mx_, model_, ps, c, qg, g, until: advance(mx_, model_, plan_fn, ps, c, qg, g, until, **kw))
    init = jax.jit(functools.partial(init_carry, max_steps=max_steps, tol=tol))
    fin = jax.jit(finish)
    compiled: dict = {}
    t = timings if timings is not None else {}
    t.update(compile_s=0.0, run_s=0.0, sizes=[], compiles={})

    def call(name, fn, *args):
        k = _program_key(name, args)
        if k not in compiled:
            t0 = time.perf_counter()
            compiled[k] = fn.lower(*args).compile()
            t["compiles"][name] = t["compiles"].get(name, 0) + 1
            t["compile_s"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled[k](*args))
        t["run_s"] += time.perf_counter() - t0
        return out

    world = (per_world, q_goal, geoms)
    carry = call("init", init, mx, model, q0, q_goal, geoms, key)
    if precompile:
        _precompile(compiled, t, adv, sizes, B, (mx, model), shared, world, carry)
    rows = np.arange(B)  # the original index of each batch row; -1 for padding
    out: dict = {}

    def store(carry, q_goal):
        res = jax.tree.map(np.asarray, call("finish", fin, carry, q_goal))
        ok = rows >= 0
        for name, v in res.items():
            if np.ndim(v) == 0:
                continue
            if name not in out:
                out[name] = np.zeros((B,) + v.shape[1:], v.dtype)
            out[name][rows[ok]] = v[ok]
        return int(res["n_steps"])

    j, j_at = 0, 0
    while True:
        until = min(j + segment, max_steps) if segment > 0 else max_steps
        carry = call("advance", adv, mx, model, (shared, world[0]), carry, world[1], world[2], jnp.int32(until))
        j = int(carry["j"])
        done = np.asarray(carry["done"])
        live = ~done & (rows >= 0)
        if j >= max_steps or not live.any():
            break
        n_live = int(live.sum())
        size = next(s for s in reversed(sizes) if s >= n_live)
        if size >= len(rows):
            continue
        t["sizes"].append((len(rows), j - j_at))
        j_at = j
        store(carry, world[1])
        t0 = time.perf_counter()
        keep = np.flatnonzero(live)
        sel = np.concatenate([keep, np.full(size - len(keep), keep[0])])
        pick = lambda a: a[jnp.asarray(sel)] if np.ndim(a) >= 1 else a  # noqa: E731
        world = jax.tree.map(pick, world)
        scalars = {k: carry[k] for k in ("j", "key")}
        carry = jax.tree.map(pick, {k: v for k, v in carry.items() if k not in scalars}) | scalars
        pad = np.arange(size) >= len(keep)
        carry["done"] = carry["done"] | jnp.asarray(pad)  # padding rows are frozen copies
        rows = np.where(pad, -1, rows[sel])
        t["run_s"] += time.perf_counter() - t0
    t["sizes"].append((len(rows), j - j_at))
    out["n_steps"] = np.int32(store(carry, world[1]))
    return out


def _program_key(name: str, args) -> tuple:
    """The cache key of one of ``rollout_compacting``'s compiled programs: its name, the arguments' tree structure
    and their shapes (concrete arrays and abstract values of the same shapes share a key)."""
    return name, jax.tree.structure(args), tuple(np.shape(x) for x in jax.tree.leaves(args))


def _at_size(tree, B: int, size: int):
    """Abstract values of ``tree`` (every leaf with a leading B axis) with that axis set to ``size``."""
    def f(a):
        shape = tuple(np.shape(a))
        assert shape and shape[0] == B, f"expected a leading axis of {B}, got {shape}"
        return jax.ShapeDtypeStruct((size,) + shape[1:], a.dtype, weak_type=getattr(a, "weak_type", False))
    return jax.tree.map(f, tree)


def _precompile(compiled: dict, t: dict, adv, sizes, B: int, models, shared, world, carry) -> None:
    """Lower the segment program at every size of ``sizes`` (tracing holds the GIL: one by one), then compile
    them in threads; fills ``compiled`` under the keys ``rollout_compacting``'s ``call`` looks up and adds the
    wall time to ``t["compile_s"]``."""
    import time
    from concurrent.futures import ThreadPoolExecutor

    scalars = {k: carry[k] for k in ("j", "key")}
    batched = {k: v for k, v in carry.items() if k not in scalars}
    t0 = time.perf_counter()
    todo = []
    for size in sizes:
        w = world if size == B else _at_size(world, B, size)
        c = batched if size == B else _at_size(batched, B, size)
        args = (*models, (shared, w[0]), c | scalars, w[1], w[2], jnp.int32(0))
        k = _program_key("advance", args)
        if k not in compiled:
            todo.append((k, adv.lower(*args)))
    with ThreadPoolExecutor(max(1, len(todo))) as ex:
        for (k, _), exe in zip(todo, ex.map(lambda kl: kl[1].compile(), todo)):
            compiled[k] = exe
            t["compiles"]["advance"] = t["compiles"].get("advance", 0) + 1
    t["compile_s"] += time.perf_counter() - t0


def straight_line_planner(horizon: int = 64, speed: float = 1.0):
    """A stand-in plan_fn: frames move linearly from the current state towards the goal (normalised space).

    Frame i is x + min(1, speed * i / horizon) * (goal - x); used for tests and as a scene-blind baseline.
    """

    def plan_fn(state, x, goal, key):
        del state, key
        a = jnp.minimum(1.0, speed * jnp.arange(horizon + 1) / horizon)[None, :, None]
        return x[:, None] + a * (goal - x)[:, None]

    return plan_fn


def summarize(res: dict, max_steps: int = 300) -> dict:
    """Success rate, mean steps (failures = max_steps), collision rate, and success without collision."""
    s = np.asarray(res["success"])
    c = np.asarray(res["collided"])
    out = {
        "episodes": int(s.size),
        "success": float(s.mean()),
        "avg_steps": float(np.where(s, np.asarray(res["steps"]), max_steps).mean()),
        "collision_rate": float(c.mean()),
        "success_collision_free": float((s & ~c).mean()),
    }
    if "plan_clearance_at_collision" in res:
        out["collisions"] = attribute_collisions(res)
    return out


def attribute_collisions(res: dict) -> dict:
    """Where the collisions of a rollout come from: ``plan`` (the tracked plan frames themselves penetrate the
    scene at the first contact), ``execution`` (the plan was clear and the PD motion between targets cut into
    the scene), and the first-contact step (median; step 1 = within the first planning step)."""
    c = np.asarray(res["collided"])
    pc = np.asarray(res["plan_clearance_at_collision"])[c]
    st = np.asarray(res["first_collision_step"])[c]
    n = int(c.sum())
    return {
        "collided": n,
        "plan": int((pc < 0).sum()),
        "execution": int((pc >= 0).sum()),
        "first_step_median": float(np.median(st)) if n else None,
        "in_first_step": int((st == 1).sum()),
        "plan_clearance_median_m": float(np.median(pc)) if n else None,
    }
