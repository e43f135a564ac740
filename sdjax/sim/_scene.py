"""Build the MuJoCo grasp-test scene (hand on 6 virtual DoF + free object) once per (hand, object, protocol).

Scene layout (MjSpec):
  * ``sim_base``: a body at the world origin carrying slide x, y, z then hinge x, y, z (so the hand root pose is
    ``(t, Rx Ry Rz)``), followed by the hand's own bodies (attached under it with prefix ``hand/``) and its 24 joints.
  * Every hand DoF (30) has a position actuator with gain ``kp`` and joint damping ``kd`` plus ``armature``, which is
    IsaacGym's PD ``tau = kp (q* - q) - kd qdot``; ctrl and force are unlimited.
  * ``object``: a free body at the origin (its body frame = the mesh frame) with mass/COM/inertia from the SimObject
    and one mesh geom per convex piece.
  * Collisions: ``contype = conaffinity = 0`` on every geom; explicit ``<pair>`` between every hand collision geom
    (all links) and every object piece, condim 3, friction ``protocol.friction``.
  * Options: gravity 0 (loads are external forces), Euler with implicit joint damping, Newton solver with few
    iterations (MJX-friendly).

Hand interface used here (``sdjax.robots.HandModel`` or anything alike):
  ``spec() -> mujoco.MjSpec`` (cleaned: no tendons/actuators, margins 0, no root joint), ``joint_names`` (24 MultiDex
  names) and ``mjcf_joint_names`` (the same joints as named in the MJCF; defaults to ``joint_names``), optional
  ``name``, ``sign``/``offset`` (24,) (MJCF q = sign * MultiDex q + offset) and ``collision_geoms`` (per link tuples
  of geom names). Without ``collision_geoms``, hand collision geoms are those with ``contype`` or ``conaffinity``
  non-zero in ``spec()``.

Object interface (``sdjax.data.objects.SimObject``): ``hulls`` (list of (verts (V, 3), faces (F, 3))), ``mass`` (kg),
``com`` (3,), ``inertia`` (3, 3) about the COM in the object frame, ``volume`` (m^3), ``points`` (N, 3).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import trimesh

from sdjax.sim._padding import HullPadding, pad_hulls
from sdjax.sim._protocol import GraspProtocol, get_protocol

HAND_PREFIX = "hand/"
ROOT_JOINTS = ("sim_tx", "sim_ty", "sim_tz", "sim_rx", "sim_ry", "sim_rz")
WRIST_JOINTS = ("WRJ2", "WRJ1")  # MultiDex names; never squeezed
POINTS_PER_GEOM = 32
SQUEEZE_OBJECT_POINTS = 2048


@dataclasses.dataclass(frozen=True, eq=False)
class GraspScene:
    """A compiled grasp-test scene plus the index maps the backends need (host-side, picklable).

    Attributes:
      model: the compiled ``mujoco.MjModel``.
      protocol: the ``GraspProtocol`` it was built for.
      hand_qpos_adr: (30,) qpos addresses of [root 6, 24 hand joints in MultiDex order].
      hand_dof_adr: (30,) dof addresses, same order.
      ctrl_of_dof: (30,) actuator id of each of those DoF (same order).
      finger_mask: (30,) bool, True for the 22 finger joints (squeezable).
      obj_body: object body id.
      obj_qpos_adr: first qpos address of the object's free joint (7 entries: pos, quat).
      obj_dof_adr: first dof address of the object's free joint (6 entries: lin world, ang local).
      obj_mass: kg.  obj_com: (3,) COM in the object frame.  obj_inertia: (3, 3) about COM, object frame.
      obj_volume: m^3.  obj_points: (N, 3) object surface points (object frame) for the squeeze contact test.
      pt_body: (P,) body id of each hand surface point.  pt_geom: (P,) geom id.
      pt_local: (P, 3) point in its geom frame.  nrm_local: (P, 3) outward unit normal in the geom frame.
      joint_sign, joint_offset: (24,) MJCF joint = sign * MultiDex joint + offset (``HandModel.to_mjcf_q``).
      hand_name, object_name: labels.
      padding: the ``HullPadding`` the object's collision pieces were built with (None: the object's own pieces).
      obj_mesh_ids: (K,) mesh ids of the object's collision pieces.
    """

    model: mujoco.MjModel
    protocol: GraspProtocol
    hand_qpos_adr: np.ndarray
    hand_dof_adr: np.ndarray
    ctrl_of_dof: np.ndarray
    finger_mask: np.ndarray
    obj_body: int
    obj_qpos_adr: int
    obj_dof_adr: int
    obj_mass: float
    obj_com: np.ndarray
    obj_inertia: np.ndarray
    obj_volume: float
    obj_points: np.ndarray
    pt_body: np.ndarray
    pt_geom: np.ndarray
    pt_local: np.ndarray
    nrm_local: np.ndarray
    joint_sign: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(24))
    joint_offset: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(24))
    hand_name: str = "hand"
    object_name: str = "object"
    padding: HullPadding | None = None
    obj_mesh_ids: tuple = ()

    def to_sim(self, q30_multidex: np.ndarray) -> np.ndarray:
        """(B, 30) [root 6, 24 MultiDex joints] -> the same with joints in the MJCF convention."""
        q = np.array(q30_multidex, np.float64, copy=True)
        q[..., 6:] = self.joint_sign * q[..., 6:] + self.joint_offset
        return q

    def from_sim(self, q30_sim: np.ndarray) -> np.ndarray:
        """Inverse of ``to_sim``."""
        q = np.array(q30_sim, np.float64, copy=True)
        q[..., 6:] = (q[..., 6:] - self.joint_offset) / self.joint_sign
        return q


def _hand_collision_geoms(spec: mujoco.MjSpec) -> list[str]:
    names = []
    for g in spec.geoms:
        if g.contype != 0 or g.conaffinity != 0:
            if not g.name:
                raise ValueError("hand spec: every collision geom needs a name (found an unnamed one); name it in spec()")
            names.append(g.name)
    if not names:
        raise ValueError("hand spec: no collision geoms (contype/conaffinity all 0)")
    return names


def _check_object(obj) -> None:
    for attr in ("hulls", "mass", "com", "inertia", "volume", "points"):
        if not hasattr(obj, attr):
            raise ValueError(f"object: missing attribute {attr!r}; expected a sdjax.data.objects.SimObject")
    if len(obj.hulls) == 0:
        raise ValueError("object.hulls: expected at least one convex piece, got 0")
    if not (np.isfinite(obj.mass) and obj.mass > 0 and obj.volume > 0):
        raise ValueError(f"object: expected mass > 0 and volume > 0, got mass={obj.mass}, volume={obj.volume}")
    inertia = np.asarray(obj.inertia, float)
    if inertia.shape != (3, 3):
        raise ValueError(f"object.inertia: expected (3, 3), got {inertia.shape}")
    pts = np.asarray(obj.points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"object.points: expected (N, 3), got {pts.shape}")


def _generic_inertial(com: np.ndarray, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The object's inertial frame moved off the special cases MuJoCo compiles differently.

    A free body whose COM is at the body origin and whose inertia is diagonal in the body frame (a centred cube,
    cylinder or sphere) gets ``body_sameframe`` / ``body_simple`` set at compile time, which changes the mass-matrix
    structure, a static of the MJX model: such an object cannot share a compiled program with the others of its
    piece bucket. Shared-program (padded) scenes therefore shift such a COM by 1 micrometre and give such an inertia
    off-diagonal terms of 1e-6 of its largest moment, far below anything the grasp test resolves.
    """
    com = np.array(com, float)
    inertia = np.array(inertia, float)
    if np.all(np.abs(com) < 1e-7):
        com = com + 1e-6
    off = inertia - np.diag(np.diag(inertia))
    if np.all(np.abs(off) <= 1e-9 * np.abs(inertia).max()):
        eps = 1e-6 * np.abs(inertia).max()
        inertia = inertia + eps * (np.ones((3, 3)) - np.eye(3))
    return com, inertia


def build_grasp_scene(hand, obj, protocol: GraspProtocol | str = "scenediffuser", *, hand_name: str | None = None,
                      object_name: str | None = None, padding: HullPadding | None = None) -> GraspScene:
    """Compile the grasp-test scene for one (hand, object, protocol); reuse it for every grasp of that object.

    Args:
      hand: a HandModel-like object (see module docstring).
      obj: a SimObject-like object (see module docstring).
      protocol: ``GraspProtocol`` or preset name.
      padding: give the object exactly ``padding.n_pieces`` pieces of ``padding.n_verts`` vertices
        (``sdjax.sim._padding``), so scenes of different objects share one compiled MJX program.
    Returns:
      GraspScene.
    Raises:
      ValueError: missing hand joints, no collision geoms, or a malformed object.
    """
    protocol = get_protocol(protocol)
    _check_object(obj)
    joint_names = list(hand.joint_names)
    mjcf_names = list(getattr(hand, "mjcf_joint_names", None) or joint_names)
    if len(joint_names) != 24 or len(mjcf_names) != 24:
        raise ValueError(f"hand: expected 24 joint names, got {len(joint_names)} / {len(mjcf_names)} (mjcf)")

    hspec = hand.spec()
    if getattr(hand, "collision_geoms", None):
        coll = [g for link in hand.collision_geoms for g in link]
    else:
        coll = _hand_collision_geoms(hspec)
    sign = np.asarray(getattr(hand, "sign", np.ones(24)), np.float64).reshape(24)
    offset = np.asarray(getattr(hand, "offset", np.zeros(24)), np.float64).reshape(24)
    hand_joint_set = {j.name for j in hspec.joints}
    missing = [n for n in mjcf_names if n not in hand_joint_set]
    if missing:
        raise ValueError(f"hand spec: joints {missing} not found; spec has {sorted(hand_joint_set)}")

    spec = mujoco.MjSpec()
    spec.modelname = "sdjax_grasp_test"
    opt = spec.option
    opt.timestep = protocol.timestep
    opt.gravity = [0.0, 0.0, 0.0]
    opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations = protocol.iterations
    opt.ls_iterations = protocol.ls_iterations
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if protocol.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.impratio = float(protocol.impratio)
    opt.noslip_iterations = int(protocol.noslip_iterations)
    opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # let instabilities show as NaN -> verdict "not finite"
    # MJX-only contact caps (C MuJoCo ignores these numerics); see GraspProtocol.mjx_max_*.
    for name, cap in (("max_geom_pairs", protocol.mjx_max_geom_pairs), ("max_contact_points", protocol.mjx_max_contacts)):
        if cap != -1:
            spec.add_numeric(name=name, data=[float(cap)], size=1)

    base = spec.worldbody.add_body(name="sim_base")
    base.mass = 0.01
    base.inertia = [1e-4, 1e-4, 1e-4]
    base.explicitinertial = True
    axes = np.eye(3)
    for i, name in enumerate(ROOT_JOINTS):
        jt = mujoco.mjtJoint.mjJNT_SLIDE if i < 3 else mujoco.mjtJoint.mjJNT_HINGE
        base.add_joint(name=name, type=jt, axis=axes[i % 3].tolist())
    # Match the child's global settings so attaching raises no conflict warnings (ours win where they matter).
    hspec.option.iterations = protocol.iterations
    hspec.option.ls_iterations = protocol.ls_iterations
    hspec.option.noslip_iterations = int(protocol.noslip_iterations)
    hspec.option.impratio = float(protocol.impratio)
    hspec.option.cone = opt.cone
    hspec.njmax = -1
    hspec.nconmax = -1
    for k in ("nuser_body", "nuser_jnt", "nuser_site", "nuser_tendon", "nuser_actuator", "nuser_sensor", "nuser_geom",
              "nuser_cam"):
        setattr(spec, k, getattr(hspec, k))
    frame = base.add_frame()
    body = hspec.worldbody.first_body()
    roots = []
    while body is not None:
        roots.append(body)
        body = hspec.worldbody.next_body(body)
    if not roots:
        raise ValueError("hand spec: worldbody has no body")
    for b in roots:
        frame.attach_body(b, HAND_PREFIX, "")

    # Object: free body at the origin, explicit inertial from the SimObject.
    obody = spec.worldbody.add_body(name="object")
    obody.add_freejoint(name="object_free")
    obody.mass = float(obj.mass)
    ipos = np.asarray(obj.com, float)
    I = np.asarray(obj.inertia, float)
    if padding is not None:
        ipos, I = _generic_inertial(ipos, I)
    obody.ipos = ipos.tolist()
    obody.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    obody.explicitinertial = True
    obj_geoms = []
    hulls = pad_hulls(obj.hulls, padding) if padding is not None else obj.hulls
    for k, (verts, faces) in enumerate(hulls):
        mname = f"object_hull{k}"
        spec.add_mesh(name=mname, uservert=np.asarray(verts, float).ravel().tolist(),
                      userface=np.asarray(faces, int).ravel().tolist())
        g = obody.add_geom(name=f"object_piece{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mname)
        g.density = 0.0
        g.rgba = [0.8, 0.5, 0.3, 1.0]
        obj_geoms.append(g.name)

    for g in spec.geoms:
        g.contype = 0
        g.conaffinity = 0
        g.margin = 0.0
        g.gap = 0.0
    for j in spec.joints:
        if j.name == "object_free":
            continue
        j.damping = [protocol.kd, 0.0, 0.0]
        j.armature = protocol.armature
        j.frictionloss = 0.0
        j.margin = 0.0
        j.stiffness = [0.0, 0.0, 0.0]
    mu = protocol.friction
    for hg in coll:
        for og in obj_geoms:
            p = spec.add_pair(geomname1=HAND_PREFIX + hg, geomname2=og)
            p.condim = 3
            p.friction = [mu, mu, 0.005, 0.0001, 0.0001]
            p.solref = list(protocol.solref)
            p.solimp = list(protocol.solimp)
            p.margin = 0.0
            p.gap = 0.0

    all_joints = list(ROOT_JOINTS) + [HAND_PREFIX + n for n in mjcf_names]
    for jn in all_joints:
        a = spec.add_actuator(name="act_" + jn, target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=protocol.kp)
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE

    model = spec.compile()

    jid = [model.joint(n).id for n in all_joints]
    hand_qpos_adr = model.jnt_qposadr[jid].astype(np.int64)
    hand_dof_adr = model.jnt_dofadr[jid].astype(np.int64)
    act_of = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
    ctrl_of_dof = np.array([act_of[j] for j in jid], np.int64)
    finger_mask = np.array([False] * 6 + [n not in WRIST_JOINTS for n in joint_names])
    if finger_mask.sum() != 22:
        raise ValueError(f"hand.joint_names: expected WRJ2 and WRJ1 among the 24 names, got {joint_names}")

    ob = model.body("object").id
    fj = model.joint("object_free").id
    pt_body, pt_geom, pt_local, nrm_local = _sample_hand_points(model, [HAND_PREFIX + n for n in coll])
    pts = np.asarray(obj.points, float)
    pts = pts[: min(len(pts), SQUEEZE_OBJECT_POINTS)]
    return GraspScene(
        model=model, protocol=protocol, hand_qpos_adr=hand_qpos_adr, hand_dof_adr=hand_dof_adr,
        ctrl_of_dof=ctrl_of_dof, finger_mask=finger_mask, obj_body=ob,
        obj_qpos_adr=int(model.jnt_qposadr[fj]), obj_dof_adr=int(model.jnt_dofadr[fj]), obj_mass=float(obj.mass),
        obj_com=np.asarray(obj.com, float), obj_inertia=I, obj_volume=float(obj.volume), obj_points=pts,
        pt_body=pt_body, pt_geom=pt_geom, pt_local=pt_local, nrm_local=nrm_local, joint_sign=sign, joint_offset=offset,
        hand_name=hand_name or getattr(hand, "name", "hand"), object_name=object_name or getattr(obj, "name", "object"),
        padding=padding, obj_mesh_ids=tuple(int(model.geom_dataid[model.geom(g).id]) for g in obj_geoms),
    )


def _geom_trimesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh:
    t = model.geom_type[g]
    s = model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=s[0])
    if t == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[16, 16])
    if t == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=24)
    if t == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * s[:3])
    if t == G.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(s[:3])
        return m
    if t == G.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        f0, nf = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        return trimesh.Trimesh(model.mesh_vert[v0:v0 + nv].copy(), model.mesh_face[f0:f0 + nf].copy(), process=True)
    raise ValueError(f"hand collision geom {model.geom(g).name!r}: unsupported type {t}")


def _sample_hand_points(model: mujoco.MjModel, geom_names: list[str], per_geom: int = POINTS_PER_GEOM, seed: int = 0):
    """Sample ``per_geom`` surface points + outward normals on each hand collision geom (geom frame), fixed seed."""
    rng = np.random.default_rng(seed)
    bodies, geoms, pts, nrms = [], [], [], []
    for name in geom_names:
        g = model.geom(name).id
        mesh = _geom_trimesh(model, g)
        p, fi = trimesh.sample.sample_surface(mesh, per_geom, seed=rng)
        pts.append(np.asarray(p))
        nrms.append(np.asarray(mesh.face_normals[fi]))
        geoms.append(np.full(per_geom, g))
        bodies.append(np.full(per_geom, model.geom_bodyid[g]))
    return (np.concatenate(bodies).astype(np.int64), np.concatenate(geoms).astype(np.int64),
            np.concatenate(pts).astype(np.float64), np.concatenate(nrms).astype(np.float64))
