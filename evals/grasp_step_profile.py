"""Where an MJX grasp-test step spends its time: the protocol's step vs the same step with parts switched off.

Settles the ``bench_grasp_eval.py`` grasp set in C MuJoCo for 30 frames (so contacts are active), tiles it to
``--batch`` rows, then times ``--steps`` vmapped ``mjx.step`` calls (compilation excluded) for:

* ``protocol``: the preset's settings (Newton, ``iterations`` / ``ls_iterations`` from the protocol);
* ``newton_1``: one Newton iteration (what an MJX-tuned model uses);
* ``line_search_10``: 10 line-search iterations (the setting before the solver sweep);
* ``no_contacts``: contacts disabled (kinematics, actuation, joint limits only);
* ``noslip``: the protocol's step plus the MJX noslip post-solver (``sdjax.sim._mjx_noslip``, the protocol's
  ``noslip_iterations`` or 10), its pair loop compiled one update per loop iteration;
* ``noslip_unrolled``: the same with one whole sweep (2 x ``mjx_noslip_contacts`` updates) per loop iteration.

The differences bound the cost of collision + contact constraints and of the solver iterations. Writes
``--out`` (default docs/results/grasp_step_profile.json, merged by machine): {runs: [{machine, batch, steps,
variant, ms_per_step, env_steps_per_s, command, date}]}.

  python evals/grasp_step_profile.py --batch 128 --steps 50
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

VARIANTS = ("protocol", "newton_1", "line_search_10", "no_contacts", "noslip", "noslip_unrolled")


def main(argv=None) -> int:
    import jax
    import jax.numpy as jnp
    import mujoco
    from bench_grasp_eval import grasp_set, make_object
    from mujoco import mjx

    from sdjax import results
    from sdjax.robots import load_hand
    from sdjax.sim import _mjx_noslip, build_grasp_scene, get_protocol
    from sdjax.sim import _mujoco_backend as mb
    from sdjax.sim._common import qpos33_to_sim, squeeze_step

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=128, help="grasps per vmapped step")
    p.add_argument("--steps", type=int, default=50, help="timed steps (after one compile run)")
    p.add_argument("--protocol", default="scenediffuser")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma list of {VARIANTS}")
    p.add_argument("--out", default=str(ROOT / "docs" / "results" / "grasp_step_profile.json"))
    a = p.parse_args(argv)
    base = get_protocol(a.protocol)
    hand = load_hand("shadowhand")
    obj, half_width = make_object("cylinder_large", 0.625)
    grasps, _ = grasp_set(hand, obj, half_width, 16, 0)
    rows = []
    for name in a.variants.split(","):
        if name not in VARIANTS:
            raise SystemExit(f"--variants: unknown {name!r}; expected some of {VARIANTS}")
        pr = {"newton_1": dataclasses.replace(base, iterations=1),
              "line_search_10": dataclasses.replace(base, ls_iterations=10)}.get(name, base)
        ns_its, ns_k = (base.noslip_iterations or 10), base.mjx_noslip_contacts
        step = {"noslip": lambda m, d: _mjx_noslip.step(m, d, ns_its, ns_k),
                "noslip_unrolled": lambda m, d: _mjx_noslip.step(m, d, ns_its, ns_k, unroll=2 * ns_k)}.get(
                    name, mjx.step)
        sc = build_grasp_scene(hand, obj, pr)
        if name == "no_contacts":
            sc.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        qp, ct = [], []
        for q in sc.to_sim(qpos33_to_sim(grasps)):
            d = mb.initial_state(sc, q)
            d.ctrl[sc.ctrl_of_dof] = q + squeeze_step(mb.squeeze_signal(sc, d), sc.finger_mask, pr.squeeze_delta)
            for _ in range(30 * pr.substeps):
                mujoco.mj_step(sc.model, d)
            qp.append(d.qpos.copy())
            ct.append(d.ctrl.copy())
        tile = lambda x: jnp.asarray(np.resize(np.array(x), (a.batch, len(x[0]))), jnp.float32)  # noqa: E731
        qp, ct = tile(qp), tile(ct)
        mx = mjx.put_model(sc.model)

        @jax.jit
        def roll(qp, ct, mx=mx, step=step):
            d0 = mjx.make_data(mx)
            return jax.vmap(lambda q, u: jax.lax.fori_loop(0, a.steps, lambda i, d: step(mx, d),
                                                           d0.replace(qpos=q, ctrl=u)).qpos)(qp, ct)

        t0 = time.perf_counter()
        jax.block_until_ready(roll(qp, ct))
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(roll(qp, ct))
        dt = time.perf_counter() - t0
        row = dict(machine=results.machine_name(), batch=a.batch, steps=a.steps, variant=name,
                   iterations=pr.iterations, ls_iterations=pr.ls_iterations, ms_per_step=1e3 * dt / a.steps,
                   env_steps_per_s=a.batch * a.steps / dt, first_call_s=compile_s)
        rows.append(results.stamp(row))
        print(f"{name:15s} {row['ms_per_step']:8.2f} ms per batch-{a.batch} step  "
              f"({row['env_steps_per_s']:,.0f} env steps/s)", flush=True)
    old = results.read_json(a.out, default={}) or {}
    key = lambda r: (r.get("machine"), r.get("batch"), r.get("variant"))  # noqa: E731
    keep = [r for r in old.get("runs", []) if key(r) not in {key(x) for x in rows}]
    results.write_json(a.out, {"runs": keep + rows})
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
