"""MJX backend of the grasp test: the whole protocol for a batch of grasps as one jitted program.

One program runs a batch whose rows may belong to different objects (``run_batch_mjx_multi``; ``run_batch_mjx`` is
the one-object case). Per bucket batch size and model *structure*, one program is compiled that
  1. sets every grasp's hand pose, runs kinematics + collision (the position stage of ``mjx.forward``), reads the
     initial penetration from the contact distances,
  2. computes the squeeze exactly as the C backend does: ``s = sum_i n_i^T J_i`` over the hand surface points that
     lie within ``squeeze_contact_dist`` of an object point (``mjx.jac`` is the same Jacobian as ``mj_jac``), then
     ``squeeze_step`` gives the PD targets,
  3. rolls out ``num_frames x substeps`` ``mjx.step`` calls with the object's damping + load wrench
     (``_common.object_xfrc`` in jax.numpy) written into ``xfrc_applied`` before every step, recording the object
     origin after every frame (``lax.scan`` over frames, ``lax.fori_loop`` over substeps, ``vmap`` over grasps).

**Several objects, one program.** The device model is an argument of the program, never a constant, so scenes of
equal structure reuse one compilation. Scenes built with the same ``HullPadding`` (``sdjax.sim._padding``) differ
only in array *values*: object mass and inertia, geom sizes and poses, hull vertices. Those model leaves are
stacked over the objects and gathered per row (``obj_idx``), so a batch can mix objects freely. MJX's hull
preprocessing would merge near-coplanar triangles differently per object; padded object meshes therefore get their
triangulated hull (``triangulated_convex``: 2V - 4 faces, 3V - 6 edges), and the NumPy-side mesh fields that only
``put_model`` and ray casting read are set to one canonical copy per structure, so the pytree structures match.

The outputs are the arrays ``_evaluate.verdicts_from_trajectories`` turns into verdicts, so both backends share the
pass rule. Batches are padded to a static bucket size (the padding rows repeat the first grasp and are dropped), and
split into chunks of the largest bucket when larger. With several local devices, the batch axis is sharded over a
``jax.sharding.Mesh`` with one ``'data'`` axis (buckets are rounded up to a multiple of the device count).

MJX computes in float32, or in float64 when the protocol asks for it (``GraspProtocol.mjx_float64``, the ``strict``
preset: without object damping float32 goes unstable; the program is then traced, compiled and run under
``jax.enable_x64``); C MuJoCo in float64. The protocol's near-rigid contacts and
Newton settings come from the scene's ``MjModel`` (``opt.iterations``, ``opt.ls_iterations``), so both backends use
the same solver settings.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh
from mujoco import mjx
from mujoco.mjx._src.types import ConvexMesh

from sdjax.sim import _mjx_noslip
from sdjax.sim._common import object_xfrc, phase_of_frame, squeeze_step
from sdjax.sim._scene import GraspScene

DEFAULT_BUCKETS = (4, 16, 64, 256, 512, 1024, 2048, 4096, 8192)
"""Static batch sizes a request is padded to (the largest is also the chunk size of larger requests)."""

INIT_MAP_BATCH = 64
"""Grasps per ``lax.map`` slice of the initial (squeeze) stage, which builds (P, N) point distances per grasp."""

_CANONICAL_STATIC = ("nmeshpoly", "nmeshpolyvert", "nmeshpolymap")
"""Static (NumPy / int) model fields besides ``mesh_*`` that differ between padded objects and that no stepping code
reads (mesh polygon counts)."""


class HandArrays(NamedTuple):
    """Hand-side index maps and surface points (same for every object of one hand)."""

    hand_qpos_adr: jax.Array  # (30,)
    hand_dof_adr: jax.Array  # (30,)
    ctrl_of_dof: jax.Array  # (30,)
    finger_mask: jax.Array  # (30,) bool
    pt_body: jax.Array  # (P,)
    pt_geom: jax.Array  # (P,)
    pt_local: jax.Array  # (P, 3) geom frame, m
    nrm_local: jax.Array  # (P, 3)


class ObjectArrays(NamedTuple):
    """Object-side data of the protocol (leading axis = object when stacked)."""

    points: jax.Array  # (N, 3) surface points, object frame, m
    com: jax.Array  # (3,)
    inertia: jax.Array  # (3, 3) about the COM, kg m^2
    mass: jax.Array  # () kg
    volume: jax.Array  # () m^3


@dataclasses.dataclass(frozen=True)
class _Static:
    """Hashable per-structure constants of the program."""

    protocol: object
    obj_qpos_adr: int
    obj_dof_adr: int
    obj_body: int
    obj_leaves: tuple  # indices of the model leaves gathered per row


def triangulated_convex(model: mujoco.MjModel, mesh_id: int) -> ConvexMesh:
    """MJX convex-mesh arrays of mesh ``mesh_id`` from its triangulated hull (no coplanar-face merging).

    Returns ConvexMesh(vert (V, 3), face (F, 3, 3) vertex coordinates per CCW triangle, face_normal (F, 3),
    edge (E, 2) vertex indices, edge_face_normal (E, 2, 3) the normals of the two faces at each edge), in the mesh
    (geom) frame.
    """
    a, n = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    hull = trimesh.convex.convex_hull(np.asarray(model.mesh_vert[a:a + n], np.float64))
    vert = np.asarray(hull.vertices)
    face = np.asarray(hull.faces)
    fv = vert[face]
    nrm = np.cross(fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    seen: dict = {}
    for f, tri in enumerate(face):
        for k in range(3):
            e = tuple(sorted((int(tri[k]), int(tri[k - 1]))))
            seen.setdefault(e, []).append(nrm[f])
    edges = [e for e, v in seen.items() if len(v) == 2]
    efn = np.array([seen[e] for e in edges])
    return jax.tree_util.tree_map(jnp.asarray, ConvexMesh(vert, fv, nrm, np.array(edges), efn))


_CANON: dict = {}


def contact_routines(protocol):
    """Context manager under which the protocol's MJX programs are traced: ``sdjax.sim._mjx_capsule.capsule_fallback``
    when ``protocol.mjx_capsule_fallback`` is set, else nothing."""
    if not getattr(protocol, "mjx_capsule_fallback", False):
        return contextlib.nullcontext()
    from sdjax.sim._mjx_capsule import capsule_fallback

    return capsule_fallback()


def precision(protocol):
    """Context manager of the protocol's MJX precision (``jax.enable_x64`` for ``mjx_float64``)."""
    if not getattr(protocol, "mjx_float64", False):
        return contextlib.nullcontext()
    enable = getattr(jax, "enable_x64", None)
    if enable is None:  # older jax
        from jax.experimental import enable_x64 as enable
    return enable(True)


def _float(protocol):
    return jnp.float64 if getattr(protocol, "mjx_float64", False) else jnp.float32


def _device_model(scene: GraspScene, device) -> mjx.Model:
    """``mjx.put_model`` of the scene; for padded scenes, triangulated object hulls and canonical mesh statics.

    Padded scenes also get ``geom_sameframe = 0`` (mjSAMEFRAME_NONE: the geom pose is computed in full) on the object
    pieces. MuJoCo sets the flag from the mesh frame, so it differs between objects (a piece whose frame is the body
    frame gets a shortcut), and MJX keeps it static: without this, objects of one piece bucket would not share a
    program.
    """
    if scene.protocol.noslip_iterations > 0 and scene.protocol.cone != "pyramidal":
        raise ValueError(f"protocol {scene.protocol.name!r} sets noslip_iterations={scene.protocol.noslip_iterations} "
                         f"with {scene.protocol.cone} cones; the MJX backend's noslip (sdjax.sim._mjx_noslip) handles "
                         "pyramidal cones only: test it with the C MuJoCo backend (backend='mujoco', --sim mujoco)")
    if scene.padding is None:
        return mjx.put_model(scene.model, device=device)
    model = copy.deepcopy(scene.model)
    pieces = np.isin(model.geom_dataid, scene.obj_mesh_ids) & (model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    model.geom_sameframe[pieces] = 0
    mx = mjx.put_model(model, device=device)
    convex = list(mx._impl.mesh_convex)
    for i in scene.obj_mesh_ids:
        convex[i] = jax.device_put(triangulated_convex(scene.model, i), device)
    mx = mx.replace(_impl=mx._impl.replace(mesh_convex=tuple(convex)))
    key = (scene.model.nmesh, scene.model.nmeshvert, scene.model.nmeshface, scene.model.ngeom, scene.padding)
    fields = [f.name for f in dataclasses.fields(mx) if f.name.startswith("mesh_") or f.name in _CANONICAL_STATIC]
    fields = [f for f in fields if not isinstance(getattr(mx, f), jax.Array)]
    canon = _CANON.setdefault(key, {f: getattr(mx, f) for f in fields}
                              | {"geom_rbound_hfield": mx._impl.geom_rbound_hfield})
    mx = mx.replace(**{f: canon[f] for f in fields})
    return mx.replace(_impl=mx._impl.replace(geom_rbound_hfield=canon["geom_rbound_hfield"]))


def _hand_arrays(scene: GraspScene, dtype) -> HandArrays:
    return HandArrays(*(jnp.asarray(getattr(scene, f), dtype if f in ("pt_local", "nrm_local") else None)
                        for f in HandArrays._fields))


def _object_arrays(scene: GraspScene, n_points: int, dtype) -> ObjectArrays:
    pts = np.resize(np.asarray(scene.obj_points, np.float64), (n_points, 3))  # repeats rows: same nearest distances
    return ObjectArrays(jnp.asarray(pts, dtype), jnp.asarray(scene.obj_com, dtype),
                        jnp.asarray(scene.obj_inertia, dtype), jnp.asarray(scene.obj_mass, dtype),
                        jnp.asarray(scene.obj_volume, dtype))


def model_fn(mx, obj_leaves, objs: ObjectArrays, static: _Static):
    """(model_of, object_of): the device model and the ``ObjectArrays`` of object row ``i`` (a traced int), the
    per-row object leaves gathered into the shared model."""
    leaves, treedef = jax.tree_util.tree_flatten(mx)

    def model_of(i):
        lv = list(leaves)
        for j, k in enumerate(static.obj_leaves):
            lv[k] = obj_leaves[j][i]
        return jax.tree_util.tree_unflatten(treedef, lv)

    def object_of(i):
        return jax.tree_util.tree_map(lambda a: a[i], objs)

    return model_of, object_of


def grasp_test_init(m, o: ObjectArrays, d0, hand: HandArrays, q, static: _Static):
    """Initial stage of one grasp test: hand at ``q`` (30,), object at the identity; initial penetration, squeeze
    targets and PD ctrl. Returns (qpos, ctrl, init_pen (), targets (30,))."""
    pr = static.protocol
    qa = static.obj_qpos_adr
    qpos = d0.qpos.at[qa + 3].set(1.0).at[hand.hand_qpos_adr].set(q)
    d = d0.replace(qpos=qpos)  # positions, COM frames (for mjx.jac) and contacts; no dynamics needed here
    d = mjx.collision(m, mjx.com_pos(m, mjx.kinematics(m, d)))
    dist = d._impl.contact.dist
    pen = jnp.maximum(0.0, -jnp.min(dist)) if dist.shape[0] else jnp.zeros(())
    R = d.geom_xmat[hand.pt_geom]  # (P, 3, 3)
    p = d.geom_xpos[hand.pt_geom] + jnp.einsum("pij,pj->pi", R, hand.pt_local)
    n = jnp.einsum("pij,pj->pi", R, hand.nrm_local)
    pts = o.points
    d2 = jnp.sum(p * p, -1)[:, None] - 2.0 * p @ pts.T + jnp.sum(pts * pts, -1)[None, :]
    near = jnp.min(d2, axis=1) < float(pr.squeeze_contact_dist) ** 2  # (P,)
    jacp = jax.vmap(lambda pt, b: mjx.jac(m, d, pt, b)[0])(p, hand.pt_body)  # (P, nv, 3)
    s = jnp.einsum("p,pvk,pk->v", near.astype(jacp.dtype), jacp, n)[hand.hand_dof_adr]
    targets = q + squeeze_step(s, hand.finger_mask, pr.squeeze_delta)
    ctrl = d.ctrl.at[hand.ctrl_of_dof].set(targets.astype(d.ctrl.dtype))
    return qpos, ctrl, pen, targets


def protocol_substep(m, o: ObjectArrays, d, phase, static: _Static):
    """One MuJoCo step of the protocol: the phase's object wrench into ``xfrc_applied``, then ``mjx.step`` (with the
    noslip post-solver of ``sdjax.sim._mjx_noslip`` between forward dynamics and integration when the protocol sets
    ``noslip_iterations``)."""
    pr = static.protocol
    qa, va, ob = static.obj_qpos_adr, static.obj_dof_adr, static.obj_body
    xf = object_xfrc(jnp, pr, d.qpos[qa:qa + 7], d.qvel[va:va + 6], phase, o.mass, o.com, o.inertia, o.volume)
    d = d.replace(xfrc_applied=d.xfrc_applied.at[ob].set(xf.astype(d.xfrc_applied.dtype)))
    if pr.noslip_iterations > 0:
        return _mjx_noslip.step(m, d, pr.noslip_iterations, pr.mjx_noslip_contacts)
    return mjx.step(m, d)


def _init_stage(model_of, object_of, d0, hand: HandArrays, obj_idx, q30, static: _Static):
    """``grasp_test_init`` of every row, ``lax.map`` in slices of ``INIT_MAP_BATCH`` (each builds (P, N) distances)."""
    def init_one(a):
        return grasp_test_init(model_of(a[0]), object_of(a[0]), d0, hand, a[1], static)

    return jax.lax.map(init_one, (obj_idx, q30), batch_size=min(INIT_MAP_BATCH, q30.shape[0]))


@functools.partial(jax.jit, static_argnames=("static",))
def _init(mx, obj_leaves, hand: HandArrays, objs: ObjectArrays, obj_idx, q30, *, static: _Static):
    """The initial stage alone (the Warp route, ``sdjax.sim._mjx_warp``, rolls out from it): (B,) object rows +
    (B, 30) hand DoF -> qpos (B, nq), ctrl (B, nu), init_pen (B,), targets (B, 30)."""
    model_of, object_of = model_fn(mx, obj_leaves, objs, static)
    d0 = mjx.make_data(mx)
    return _init_stage(model_of, object_of, d0, hand, obj_idx, q30.astype(d0.qpos.dtype), static)


@functools.partial(jax.jit, static_argnames=("static",))
def _run(mx, obj_leaves, hand: HandArrays, objs: ObjectArrays, obj_idx, q30, *, static: _Static):
    """(B,) object rows + (B, 30) hand DoF -> frame_pos (B, F + 1, 3), init_pen (B,), targets (B, 30), finite (B,)."""
    pr = static.protocol
    qa = static.obj_qpos_adr
    model_of, object_of = model_fn(mx, obj_leaves, objs, static)
    d0 = mjx.make_data(mx)
    q30 = q30.astype(d0.qpos.dtype)

    def rollout_one(i, qpos, ctrl):
        m, o = model_of(i), object_of(i)

        def frame(d, f):
            phase = phase_of_frame(f, pr)
            d = jax.lax.fori_loop(0, pr.substeps, lambda _, x: protocol_substep(m, o, x, phase, static), d)
            return d, d.qpos[qa:qa + 3]

        d = d0.replace(qpos=qpos, ctrl=ctrl)
        pos0 = d.qpos[qa:qa + 3]
        d, pos = jax.lax.scan(frame, d, jnp.arange(pr.num_frames))
        pos = jnp.concatenate([pos0[None], pos], axis=0)
        return pos, jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(pos))

    qpos, ctrl, pen, targets = _init_stage(model_of, object_of, d0, hand, obj_idx, q30, static)
    pos, finite = jax.vmap(rollout_one)(obj_idx, qpos, ctrl)
    return pos, pen, targets, finite


@dataclasses.dataclass(frozen=True, eq=False)
class MjxProgram:
    """Device data of one or more scenes of equal structure, and the static constants of their program.

    Attributes:
      scenes: the ``GraspScene`` s (row ``obj_idx`` of a batch refers to ``scenes[obj_idx]``).
      mx: ``mjx.Model`` of ``scenes[0]`` (its object leaves are replaced per row).
      obj_leaves: per-object stacked model leaves (tuple of (n_obj, ...) arrays), indices in ``static.obj_leaves``.
      hand: ``HandArrays``.  objs: stacked ``ObjectArrays``.  static: ``_Static``.
      mesh: a ``jax.sharding.Mesh`` with axis ``'data'`` or None.
    """

    scenes: tuple
    mx: mjx.Model
    obj_leaves: tuple
    hand: HandArrays
    objs: ObjectArrays
    static: _Static
    mesh: jax.sharding.Mesh | None

    @property
    def num_devices(self) -> int:
        return 1 if self.mesh is None else int(self.mesh.devices.size)

    def sharding(self):
        """NamedSharding of the batch axis (None on one device)."""
        if self.mesh is None:
            return None
        return jax.sharding.NamedSharding(self.mesh, jax.sharding.PartitionSpec("data"))


def _check_compatible(scenes) -> None:
    s0 = scenes[0]
    for s in scenes[1:]:
        for f in ("hand_qpos_adr", "hand_dof_adr", "ctrl_of_dof", "finger_mask", "pt_body", "pt_geom", "pt_local",
                  "nrm_local"):
            if not np.array_equal(getattr(s, f), getattr(s0, f)):
                raise ValueError(f"scenes: {s.object_name!r} and {s0.object_name!r} differ in hand field {f!r}; one "
                                 "program needs the same hand")
        if s.protocol != s0.protocol:
            raise ValueError(f"scenes: protocols differ ({s.protocol.name!r} vs {s0.protocol.name!r})")
        if (s.obj_qpos_adr, s.obj_dof_adr, s.obj_body) != (s0.obj_qpos_adr, s0.obj_dof_adr, s0.obj_body):
            raise ValueError("scenes: object body / joint addresses differ; build them with the same hand")


def program_for_scenes(scenes, num_devices: int | None = None) -> MjxProgram:
    """Device data of ``scenes`` (one scene, or several of equal structure: built with the same hand, protocol and
    ``HullPadding``) for ``run_batch_mjx_multi``.

    Raises:
      ValueError: ``num_devices`` out of range, or scenes of different structure (with the field that differs).
    """
    scenes = tuple(scenes)
    if not scenes:
        raise ValueError("scenes: expected at least one GraspScene")
    devs = jax.local_devices()
    k = len(devs) if num_devices is None else int(num_devices)
    if not 1 <= k <= len(devs):
        raise ValueError(f"num_devices: expected 1..{len(devs)}, got {num_devices!r}")
    if len(scenes) > 1:
        _check_compatible(scenes)
        if any(s.padding is None for s in scenes) or len({s.padding for s in scenes}) > 1:
            raise ValueError("scenes: several objects share one program only when built with the same HullPadding "
                             "(build_grasp_scene(..., padding=HullPadding(...)))")
    with precision(scenes[0].protocol):
        return _program(scenes, devs, k)


def _program(scenes, devs, k) -> MjxProgram:
    mxs = [_device_model(s, devs[0]) for s in scenes]
    leaves0, tree0 = jax.tree_util.tree_flatten(mxs[0])
    flat = [leaves0]
    for s, m in zip(scenes[1:], mxs[1:]):
        lv, tr = jax.tree_util.tree_flatten(m)
        if tr != tree0:
            raise ValueError(f"scenes: the device model of {s.object_name!r} has another structure than that of "
                             f"{scenes[0].object_name!r} (a static field differs); use one HullPadding for both")
        bad = [i for i, (a, b) in enumerate(zip(leaves0, lv)) if a.shape != b.shape or a.dtype != b.dtype]
        if bad:
            raise ValueError(f"scenes: model array shapes differ between {s.object_name!r} and "
                             f"{scenes[0].object_name!r} ({len(bad)} arrays)")
        flat.append(lv)
    idx = tuple(i for i in range(len(leaves0))
                if any(not np.array_equal(np.asarray(leaves0[i]), np.asarray(f[i])) for f in flat[1:]))
    obj_leaves = tuple(jnp.stack([f[i] for f in flat]) for i in idx)
    n_pts = max(len(s.obj_points) for s in scenes)
    dt = _float(scenes[0].protocol)
    objs = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[_object_arrays(s, n_pts, dt) for s in scenes])
    s0 = scenes[0]
    static = _Static(protocol=s0.protocol, obj_qpos_adr=int(s0.obj_qpos_adr), obj_dof_adr=int(s0.obj_dof_adr),
                     obj_body=int(s0.obj_body), obj_leaves=idx)
    mx, hand, mesh = mxs[0], _hand_arrays(s0, dt), None
    if k > 1:  # replicate the model and object tables over the mesh; the batch axis is sharded over 'data'
        mesh = jax.sharding.Mesh(np.array(devs[:k]), ("data",))
        rep = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        mx, obj_leaves, hand, objs = jax.device_put((mx, obj_leaves, hand, objs), rep)
    return MjxProgram(scenes=scenes, mx=mx, obj_leaves=obj_leaves, hand=hand, objs=objs, static=static, mesh=mesh)


@functools.lru_cache(maxsize=4)
def program_for(scene: GraspScene, num_devices: int | None = None) -> MjxProgram:
    """``program_for_scenes((scene,))``, cached per scene object."""
    return program_for_scenes((scene,), num_devices)


def bucket_size(n: int, buckets=DEFAULT_BUCKETS, multiple: int = 1) -> int:
    """Smallest bucket >= n (n <= max bucket), rounded up to a multiple of ``multiple`` (the device count)."""
    if n < 1:
        raise ValueError(f"n: expected >= 1, got {n}")
    b = next((x for x in sorted(buckets) if x >= n), max(buckets))
    return int(-(-b // multiple) * multiple)


def _chunks(B: int, buckets, multiple: int):
    top = bucket_size(max(buckets), buckets, multiple)
    out, start = [], 0
    while start < B:
        n = min(top, B - start)
        out.append((start, n, bucket_size(n, buckets, multiple)))
        start += n
    return out


def _check_q30(q30) -> np.ndarray:
    q = np.asarray(q30, np.float64)
    if q.ndim != 2 or q.shape[1] != 30:
        raise ValueError(f"q30: expected (B, 30), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q30: non-finite values")
    return q


def run_batch_mjx_multi(program: MjxProgram, obj_idx: np.ndarray, q30: np.ndarray, *, buckets=DEFAULT_BUCKETS,
                        timings: dict | None = None):
    """Run the grasp test in MJX for rows of several objects at once.

    Args:
      program: ``program_for_scenes`` result.
      obj_idx: (B,) int, row -> index into ``program.scenes``.
      q30: (B, 30) simulator-convention hand DoF of each row (that row's ``GraspScene.to_sim`` applied).
      buckets: static batch sizes; B is padded to the next one (chunks of the largest one when B exceeds it).
      timings: optional dict; receives ``compile_s`` (seconds spent compiling new programs) and ``run_s``.
    Returns:
      frame_pos (B, num_frames + 1, 3) object origin after every frame (m), init_pen (B,) m, targets (B, 30),
      finite (B,) bool; NumPy float64 / bool.
    Raises:
      ValueError: q30 not (B, 30) or not finite, obj_idx of another length or out of range.
    """
    q = _check_q30(q30)
    oi = np.asarray(obj_idx, np.int64).reshape(-1)
    if len(oi) != len(q):
        raise ValueError(f"obj_idx: expected {len(q)} entries (one per grasp), got {len(oi)}")
    if len(oi) and (oi.min() < 0 or oi.max() >= len(program.scenes)):
        raise ValueError(f"obj_idx: expected values in 0..{len(program.scenes) - 1}, got {oi.min()}..{oi.max()}")
    F = program.static.protocol.num_frames
    B = len(q)
    if B == 0:
        return np.zeros((0, F + 1, 3)), np.zeros(0), np.zeros((0, 30)), np.zeros(0, bool)
    run_chunks = _run_chunks_warp if program.static.protocol.mjx_impl == "warp" else _run_chunks
    with precision(program.static.protocol):
        outs, compile_s, run_s = run_chunks(program, oi, q, buckets)
    if timings is not None:
        timings["compile_s"] = timings.get("compile_s", 0.0) + compile_s
        timings["run_s"] = timings.get("run_s", 0.0) + run_s
    pos, pen, targets, finite = (np.concatenate([o[i] for o in outs]) for i in range(4))
    return pos.astype(np.float64), pen.astype(np.float64), targets.astype(np.float64), finite.astype(bool)


def _run_chunks(program: MjxProgram, oi: np.ndarray, q: np.ndarray, buckets):
    sh = program.sharding()
    compile_s = run_s = 0.0
    outs = []
    for start, n, b in _chunks(len(q), buckets, program.num_devices):
        pad = lambda a: np.concatenate([a[start:start + n], np.repeat(a[start:start + 1], b - n, axis=0)])  # noqa: E731
        x, ix = pad(q).astype(_float(program.static.protocol)), pad(oi).astype(np.int32)
        x, ix = (jax.device_put(x, sh), jax.device_put(ix, sh)) if sh is not None else (jnp.asarray(x), jnp.asarray(ix))
        t0 = time.perf_counter()
        compiled = _compiled(program, b, sh)
        compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        res = jax.block_until_ready(compiled(program.mx, program.obj_leaves, program.hand, program.objs, ix, x))
        run_s += time.perf_counter() - t0
        outs.append([np.asarray(r)[:n] for r in res])
    return outs, compile_s, run_s


def _run_chunks_warp(program: MjxProgram, oi: np.ndarray, q: np.ndarray, buckets):
    """The Warp route (``GraspProtocol.mjx_impl == "warp"``): per object, per chunk, the JAX initial stage (with the
    capsule fallback) and the Warp rollout (``sdjax.sim._mjx_warp.rollout``); one device. Returns one output list
    in the ``_run_chunks`` layout, rows in their original order."""
    from sdjax.sim import _mjx_warp

    _mjx_warp.check_available()
    if program.num_devices > 1:
        raise ValueError("GraspProtocol(mjx_impl='warp') runs on one device; pass num_devices=1")
    F, dt = program.static.protocol.num_frames, _float(program.static.protocol)
    pos, pen = np.zeros((len(q), F + 1, 3)), np.zeros(len(q))
    targets, finite = np.zeros((len(q), 30)), np.zeros(len(q), bool)
    t = {"compile_s": 0.0, "run_s": 0.0}
    for j in sorted(set(oi.tolist())):
        rows = np.where(oi == j)[0]
        for start, n, b in _chunks(len(rows), buckets, 1):
            r = rows[start:start + n]
            x = np.concatenate([q[r], np.repeat(q[r[:1]], b - n, axis=0)]).astype(dt)
            ix = np.full(b, j, np.int32)
            t0 = time.perf_counter()
            compiled = _compiled(program, b, None, fn=_init, fallback=True)
            t["compile_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            qpos, ctrl, p0, tg = jax.block_until_ready(compiled(program.mx, program.obj_leaves, program.hand,
                                                                program.objs, jnp.asarray(ix), jnp.asarray(x)))
            t["run_s"] += time.perf_counter() - t0
            o = jax.tree_util.tree_map(lambda a: a[j], program.objs)
            pos[r], finite[r] = _mjx_warp.rollout(program.scenes[j], qpos, ctrl, n, o, program.static, timings=t)
            pen[r], targets[r] = np.asarray(p0)[:n], np.asarray(tg)[:n]
    return [[pos, pen, targets, finite]], t["compile_s"], t["run_s"]


def run_batch_mjx(scene: GraspScene, q30: np.ndarray, *, buckets=DEFAULT_BUCKETS, num_devices: int | None = None,
                  timings: dict | None = None):
    """Run the grasp test for ``q30`` (B, 30) simulator-convention hand DoF (``GraspScene.to_sim`` applied) of one
    object in MJX. Same returns and errors as ``run_batch_mjx_multi``; ``num_devices``: local devices to shard the
    batch over (default all)."""
    q = _check_q30(q30)
    return run_batch_mjx_multi(program_for(scene, num_devices), np.zeros(len(q), np.int64), q, buckets=buckets,
                               timings=timings)


_COMPILED: dict = {}


def _spec(a, sharding=None):
    return jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding)


def structure_key(prog: MjxProgram) -> tuple:
    """What a compiled program of ``prog`` depends on: the argument trees' structure, shapes and dtypes, the static
    constants and the device count (the compile caches add batch size and program kind)."""
    args = (prog.mx, prog.obj_leaves, prog.hand, prog.objs)
    sig = jax.tree_util.tree_map(lambda a: (a.shape, str(a.dtype)), args)
    return (jax.tree_util.tree_structure(args), str(jax.tree_util.tree_leaves(sig)), prog.static, prog.num_devices)


def _compile_key(prog: MjxProgram, b: int, fn, fallback: bool):
    return (*structure_key(prog), b, fn.__name__, fallback)


def _lower(prog: MjxProgram, b: int, sharding, fn, fallback: bool):
    args = (prog.mx, prog.obj_leaves, prog.hand, prog.objs)
    rep = None if sharding is None else jax.sharding.NamedSharding(prog.mesh, jax.sharding.PartitionSpec())
    specs = jax.tree_util.tree_map(lambda a: _spec(a, rep), args)
    pr = dataclasses.replace(prog.static.protocol, mjx_capsule_fallback=True) if fallback else prog.static.protocol
    with contact_routines(pr):
        return fn.lower(*specs, _spec(np.zeros(b, np.int32), sharding),
                        _spec(np.zeros((b, 30), _float(prog.static.protocol)), sharding), static=prog.static)


def _compiled(prog: MjxProgram, b: int, sharding, fn=None, fallback: bool = False):
    """AOT-compiled program ``fn`` (default ``_run``; ``_init``) for batch ``b`` (cached by model structure, argument
    shapes and constants), so compile time is measured apart from run time and programs of equal structure are
    compiled once. ``fallback``: trace under the capsule fallback whatever the protocol says."""
    fn = _run if fn is None else fn
    key = _compile_key(prog, b, fn, fallback)
    if key not in _COMPILED:
        _COMPILED[key] = _lower(prog, b, sharding, fn, fallback).compile()
    return _COMPILED[key]


def compile_side_by_side(lowered: dict, threads: int | None = None) -> dict:
    """``{key: lowered.compile()}`` for every entry, the XLA compiles running in ``threads`` threads (default: one
    per entry, at most the CPU count). XLA compiles outside the GIL, so programs that would each take tens of
    seconds compile together on a many-core host; tracing (``lower``) stays with the caller, on one thread."""
    import concurrent.futures as cf

    if not lowered:
        return {}
    n = max(1, min(threads or os.cpu_count() or 1, len(lowered)))
    with cf.ThreadPoolExecutor(n) as ex:
        futs = {k: ex.submit(low.compile) for k, low in lowered.items()}
        return {k: f.result() for k, f in futs.items()}


def precompile(jobs, *, buckets=DEFAULT_BUCKETS, threads: int | None = None) -> float:
    """Compile, side by side, the ``_run`` programs that ``run_batch_mjx_multi`` will need; returns wall seconds.

    Args:
      jobs: iterable of (MjxProgram, n_rows) pairs: the program and how many rows it will be given (the batch
        sizes follow from ``buckets`` as in ``run_batch_mjx_multi``).
      buckets: the static batch sizes the run will use.
      threads: compile threads (default: one per program, at most the CPU count).

    Programs already compiled are skipped; the rest are traced one after another and compiled together
    (``compile_side_by_side``), so the compiles of a call over objects of several piece buckets overlap instead of
    running one after another. Only the JAX implementation (``mjx_impl="jax"``) is precompiled; Warp programs
    compile on use.
    """
    t0 = time.perf_counter()
    lowered = {}
    for prog, n_rows in jobs:
        if prog.static.protocol.mjx_impl == "warp" or n_rows < 1:
            continue
        sh = prog.sharding()
        for b in sorted({b for _, _, b in _chunks(int(n_rows), buckets, prog.num_devices)}):
            key = _compile_key(prog, b, _run, False)
            if key not in _COMPILED and key not in lowered:
                with precision(prog.static.protocol):
                    lowered[key] = _lower(prog, b, sh, _run, False)
    _COMPILED.update(compile_side_by_side(lowered, threads))
    return time.perf_counter() - t0
