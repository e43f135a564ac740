"""MuJoCo's noslip post-solver for MJX's JAX implementation (pyramidal friction cones), one world.

MJX (mujoco-mjx 3.17) has no noslip solver: it ignores ``opt.noslip_iterations``. C MuJoCo runs it inside
``mj_fwdConstraint`` after the main (Newton) solve: Gauss-Seidel sweeps over the friction part of every contact,
with the constraint regularisation left out, so a held object stops creeping under a steady load (soft friction
constraints let it slip at a speed proportional to the regularisation; see ``sdjax.sim._protocol``).

The rule, for a pyramidal contact of condim 3 with edge rows (t1+, t1-, t2+, t2-): for each pair of opposing edges
(rows a, b) the sum ``f_a + f_b`` (the pair's share of the normal force) stays fixed and its split
``f_a = mid + y, f_b = mid - y``, ``|y| <= mid``, minimises the quadratic

    0.5 f^T A f + f^T (J qacc_smooth - aref),      A = J M^-1 J^T   (no regulariser R),

over the pair with every other force held: with the pair's residual ``r = J qacc - aref`` at the current forces,
``K1 = A_aa + A_bb - 2 A_ab`` and ``K0 = mid (A_aa - A_bb) + (r_a - (A f)_a) - (r_b - (A f)_b)``, ``y = -K0 / K1``
clamped to ``[-mid, mid]`` (C MuJoCo's form; computed here as the equal ``y <- y - (r_a - r_b) / K1`` with
``r_a - r_b = u . qacc - (aref_a - aref_b)``, ``u = J_a - J_b``, ``K1 = u . M^-1 u``); a step that would raise the
pair's cost is undone, as in C MuJoCo. Joint limits and the
other constraint rows keep the main solver's forces. The result replaces ``efc_force``, ``qfrc_constraint`` and
``qacc``, which the Euler integrator then reads (``mjx.euler``).

Differences from C MuJoCo, both deliberate:
  * the sweeps visit only the ``max_contacts`` contacts with the largest normal force (their edge-force sum) of
    the world, heaviest first, not every contact in address order: MJX keeps a constraint row for every potential
    contact (touching or not), and an untouched one has ``mid = 0`` and cannot change, so skipping them changes
    nothing while fewer than ``max_contacts`` contacts carry force;
  * a fixed number of sweeps (``iterations``) instead of stopping at ``opt.noslip_tolerance``.

Cost per world and call: ``2 K`` back-substitutions with the factored mass matrix (one per pair's difference
direction) and ``iterations x 2 K`` sequential pair updates, one dot product and one axpy of length ``nv`` each
(``K = max_contacts``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import smooth

_MINVAL = 1e-10
"""Pairs whose ``K1`` falls below this keep their split (C MuJoCo: ``mjMINVAL``, and it resets such a pair to
``y = 0``; either way ``u = J_a - J_b`` is ~0, so qacc does not change; float32 needs a larger floor)."""


def pyramid_rows(d: mjx.Data) -> np.ndarray:
    """(ncon, 4) constraint-row indices of the edge rows of every contact of ``d`` (static: MJX keeps one row block
    per potential contact). Raises ValueError unless every contact is a pyramidal condim-3 one."""
    con = d._impl.contact
    dim = np.asarray(con.dim)
    if dim.size and not np.all(dim == 3):
        raise ValueError(f"noslip for MJX supports condim-3 contacts only, got condim {sorted(set(dim.tolist()))}")
    addr = np.asarray(con.efc_address)
    return addr[:, None] + np.arange(4)[None, :]


def noslip(m: mjx.Model, d: mjx.Data, iterations: int, max_contacts: int = 32, unroll: int = 1) -> mjx.Data:
    """``d`` after ``mjx.forward`` -> ``d`` with its contact friction re-solved without regularisation.

    Args:
      m, d: one world's model and data, ``d`` straight after ``mjx.forward`` (constraint rows, forces, factored M).
      iterations: Gauss-Seidel sweeps (``opt.noslip_iterations``).
      max_contacts: K, the contacts (largest normal force first) the sweeps visit.
      unroll: pair updates per iteration of the compiled loop (``lax.fori_loop``'s ``unroll``; a GPU pays a fixed
        cost per loop iteration, ``evals/grasp_step_profile.py`` measures it).
    Returns ``d`` with ``efc_force`` (nefc,), ``qfrc_constraint`` (nv,) and ``qacc`` (nv,) updated.
    """
    if m.opt.cone != mjx.ConeType.PYRAMIDAL:
        raise ValueError("noslip for MJX is implemented for pyramidal friction cones only (opt.cone)")
    rows = pyramid_rows(d)
    if rows.shape[0] == 0 or iterations <= 0:
        return d
    k = int(min(max_contacts, rows.shape[0]))
    J, aref, force = d._impl.efc_J, d._impl.efc_aref, d._impl.efc_force
    # the K contacts carrying the largest normal force (sum of their edge forces)
    load = force[jnp.asarray(rows)].sum(axis=1)  # (ncon,)
    _, idx = jax.lax.top_k(load, k)
    rk = jnp.asarray(rows)[idx].reshape(2 * k, 2)  # (2K, 2): the rows (a, b) of each pair of opposing edges
    # only the split of a pair changes (f_a = mid + y, f_b = mid - y), so each pair needs its difference direction:
    # u = J_a - J_b, w = M^-1 u, K1 = u.w = A_aa + A_bb - 2 A_ab, and r_a - r_b = u.qacc - (aref_a - aref_b)
    u = J[rk[:, 0]] - J[rk[:, 1]]  # (2K, nv)
    w = jax.vmap(lambda v: smooth.solve_m(m, d, v))(u)  # (2K, nv)
    k1 = jnp.sum(u * w, axis=1)
    daref = aref[rk[:, 0]] - aref[rk[:, 1]]
    fa, fb = force[rk[:, 0]], force[rk[:, 1]]
    mid, y0 = 0.5 * (fa + fb), 0.5 * (fa - fb)
    qacc0 = d.qacc_smooth + smooth.solve_m(m, d, d.qfrc_constraint)
    inv_k1 = jnp.where(k1 < _MINVAL, 0.0, 1.0 / jnp.where(k1 < _MINVAL, 1.0, k1))

    def pair_update(i, carry):
        y, qacc = carry
        p = i % (2 * k)
        g = u[p] @ qacc - daref[p]  # r_a - r_b at the current forces
        y_new = jnp.clip(y[p] - g * inv_k1[p], -mid[p], mid[p])  # K1 ~ 0: y stays (C MuJoCo sets y = 0, mid kept)
        delta = y_new - y[p]
        keep = 0.5 * delta * delta * k1[p] + delta * g <= 1e-10  # C MuJoCo undoes a step that raises the cost
        delta = jnp.where(keep, delta, 0.0)
        return y.at[p].add(delta), qacc + w[p] * delta

    y, qacc = jax.lax.fori_loop(0, int(iterations) * 2 * k, pair_update, (y0, qacc0), unroll=int(unroll))
    new_force = force.at[rk[:, 0]].set(mid + y).at[rk[:, 1]].set(mid - y)
    qfrc = d.qfrc_constraint + u.T @ (y - y0)  # J_a^T dy - J_b^T dy per pair
    return d.replace(qfrc_constraint=qfrc, qacc=qacc).tree_replace({"_impl.efc_force": new_force})


def step(m: mjx.Model, d: mjx.Data, iterations: int, max_contacts: int = 32, unroll: int = 1) -> mjx.Data:
    """``mjx.step`` with the noslip post-solver between the forward dynamics and the (Euler) integration."""
    if m.opt.integrator != mjx.IntegratorType.EULER:
        raise ValueError("noslip for MJX is wired into the Euler integrator only (opt.integrator)")
    d = mjx.forward(m, d)
    d = noslip(m, d, iterations, max_contacts, unroll)
    return mjx.euler(m, d)
