"""Differentiable per-grasp energy in the spirit of DexGraspNet (Wang et al., ICRA 2023), written for one grasp.

E(x, c) = E_fc + w_dis E_dis + w_pen (E_pen_hand + E_pen_obj) + w_spen E_spen + w_joint E_joint

with x = qpos33 (translation, 6-D rotation = first two columns of R, 24 MultiDex joints) and c (K,) indices of the
contact points among the hand's contact candidates.

  * E_fc: relaxed force closure. With contact positions p_k (m) and the object's outward unit normals n_k at them
    (SDF gradient), E_fc = |sum_k f_k n_k| + |sum_k f_k (p_k - centre) x n_k| (net wrench of normal forces f_k: all
    1 as DexGraspNet, or contact 0 at ``EnergyWeights.fc_first_force``).
  * E_dis: sum_k |sdf(p_k)|, contact distance to the object surface, m.
  * E_pen_hand: sum over hand surface points of max(-sdf, 0) (hand into object), m.
  * E_pen_obj: sum over object points and hand sphere proxies of max(r - |o - s|, 0) (object into hand), m.
  * E_pen_sphere: sum over hand sphere proxies of max(r - sdf(s), 0), m: the same spheres against the object's SDF,
    which unlike the object's surface samples leaves no gaps between points on a large object (weight
    ``w_pen_sphere``, 0 by default).
  * E_spen: sum over allowed sphere pairs of different links of max(r_i + r_j - |s_i - s_j|, 0), m.
  * E_joint: sum of limit violations, rad.

Everything is per grasp: `vmap` over a batch; no term couples grasps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sdjax.data.sdf import SDFGrid, sdf_value
from sdjax.robots import HandModel, Kinematics, build_kinematics, fk, link_points, link_spheres, qpos33_to_pose
from sdjax.synth._closing import closing_masks

# Links whose surface points may serve as contacts (name suffixes; finger phalanges and the palm).
_CONTACT_LINK_SUFFIXES = ("distal", "middle", "proximal", "palm")


@struct.dataclass
class SynthHand:
    """Hand data for the synthesizer (pytree).

    Attributes:
      kin: kinematics with the hand surface points used for hand-into-object penetration.
      contact_local: (C, 3) contact candidate points in link frames, m.
      contact_link: (C,) int32 link of each candidate.
      sphere_local: (S, 3) sphere proxy centres in link frames, m.
      sphere_radius: (S,) m.
      sphere_link: (S,) int32.
      self_pairs: (S, S) float 1 for sphere pairs checked for self-penetration (different, non-adjacent links,
        not already overlapping at the reference poses), else 0.
      palm_centre: (3,) palm centre in the root frame at the open pose, m.
      palm_normal: (3,) unit palmar direction in the root frame.
      contact_thumb: (C,) float 1 for candidates on thumb links (names starting with "th"), else 0.
      finger_axis: (3,) unit direction from the palm centre towards the non-thumb fingertips at the open pose, in
        the root frame, orthogonal to ``palm_normal`` (the axis the fingers curl along).
      close_joint: (Q,) float 1 for the joints finger closing advances (``sdjax.synth._closing``), else 0.
      carried: (Q, L) float 1 where link l is moved by joint q (its own link or a descendant).
    """

    kin: Kinematics
    contact_local: jax.Array
    contact_link: jax.Array
    sphere_local: jax.Array
    sphere_radius: jax.Array
    sphere_link: jax.Array
    self_pairs: jax.Array
    palm_centre: jax.Array
    palm_normal: jax.Array
    contact_thumb: jax.Array
    finger_axis: jax.Array
    close_joint: jax.Array
    carried: jax.Array

    @property
    def num_candidates(self) -> int:
        return int(self.contact_local.shape[0])


@struct.dataclass
class SynthObject:
    """Object data for the synthesizer (pytree, object frame).

    Attributes:
      points: (M, 3) surface points for object-into-hand penetration, m.
      sdf: SDF grid (negative inside).
      centre: (3,) reference point for torques (the centre of mass), m.
      radius: () max distance of the surface points from the centre, m.
    """

    points: jax.Array
    sdf: SDFGrid
    centre: jax.Array
    radius: jax.Array


@struct.dataclass
class EnergyWeights:
    """Term weights (DexGraspNet's defaults: w_dis 100, w_pen 100, w_spen 10, w_joint 1).

    ``w_pen_sphere`` weighs E_pen_sphere, the hand's sphere proxies (the collision capsules the physics test touches
    with) against the object's SDF. E_pen_obj tests the same spheres against the object's surface samples only,
    whose spacing on a large object (a 10 cm can: about 15 mm between 256 samples) lets a sphere sink between them.
    It is static (a compile-time constant), so at its default 0 the term and its gradient are left out of the
    optimiser's program rather than computed and multiplied by zero.

    ``fc_first_force`` is the normal-force magnitude of contact 0 in E_fc relative to the others (1: unit forces
    everywhere, as DexGraspNet). With ``SynthConfig.thumb_opposition`` contact 0 is the thumb's, and with unit forces
    a thumb pinching against K - 1 finger contacts on the opposite face leaves |sum_k n_k| = K - 2, so E_fc then
    rewards spreading the finger contacts over several faces, which only small objects allow; K - 1 balances the
    thumb against the other contacts (E_fc = 0 for that pinch through the centre).
    """

    w_dis: float = 100.0
    w_pen: float = 100.0
    w_spen: float = 10.0
    w_joint: float = 1.0
    fc_first_force: float = 1.0
    w_pen_sphere: float = struct.field(pytree_node=False, default=0.0)


def synth_object(obj, n_points: int = 512) -> SynthObject:
    """`SynthObject` from a `sdjax.data.SimObject` (first ``n_points`` of its area-uniform surface samples)."""
    pts = np.asarray(obj.points[:n_points], dtype=np.float32)
    centre = np.asarray(obj.com, dtype=np.float32)
    sdf = SDFGrid(
        origin=jnp.asarray(obj.sdf.origin, jnp.float32),
        spacing=jnp.asarray(obj.sdf.spacing, jnp.float32),
        values=jnp.asarray(obj.sdf.values, jnp.float32),
    )
    radius = float(np.linalg.norm(np.asarray(obj.points) - centre, axis=-1).max())
    return SynthObject(points=jnp.asarray(pts), sdf=sdf, centre=jnp.asarray(centre), radius=jnp.asarray(radius))


def _fps(x: np.ndarray, k: int) -> np.ndarray:
    idx = [0]
    d = np.linalg.norm(x - x[0], axis=-1)
    for _ in range(1, min(k, len(x))):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(x - x[i], axis=-1))
    return np.asarray(idx)


def build_synth_hand(hand: HandModel, *, contacts_per_link: int = 6, palm_normal=(0.0, -1.0, 0.0)) -> SynthHand:
    """Precompute contact candidates, sphere proxies and self-collision pairs of ``hand`` (host side).

    Contact candidates: on each finger phalanx and the palm, the ``contacts_per_link`` farthest-point-sampled
    surface points among those whose normal faces the palmar side (normal . palm_normal > 0.3 at the open pose).

    Args:
      hand: the hand model (its surface points become the penetration points).
      contacts_per_link: candidates per contact link.
      palm_normal: palmar direction in the root frame (-y for the three Shadow hands).
    """
    kin = build_kinematics(hand)
    pn = np.asarray(palm_normal, dtype=np.float64)
    pn = pn / np.linalg.norm(pn)
    q_open = np.clip(np.zeros(24), hand.lower, hand.upper)
    pos, rot = fk(kin, jnp.zeros(3), jnp.eye(3), jnp.asarray(q_open, jnp.float32))
    pos, rot = np.asarray(pos), np.asarray(rot)
    cl, cll = [], []
    for li, name in enumerate(hand.link_names):
        if not name.split(":")[-1].endswith(_CONTACT_LINK_SUFFIXES):
            continue
        sel = np.where(hand.surface_link == li)[0]
        if len(sel) == 0:
            continue
        n_root = hand.surface_normals[sel] @ rot[li].T
        sel = sel[n_root @ pn > 0.3]
        if len(sel) == 0:
            continue
        pick = sel[_fps(hand.surface_points[sel], contacts_per_link)]
        cl.append(hand.surface_points[pick])
        cll.append(np.full(len(pick), li, dtype=np.int32))
    contact_local, contact_link = np.concatenate(cl), np.concatenate(cll)
    sc, sr, sl = link_spheres(hand)
    parents = np.asarray(kin.parents)
    adjacent = np.zeros((hand.num_links, hand.num_links), bool)
    for i, p in enumerate(parents):
        if p >= 0:
            adjacent[i, p] = adjacent[p, i] = True
            gp = parents[p]
            if gp >= 0:  # knuckle links sit on zero-length bodies: skip grandparents too
                adjacent[i, gp] = adjacent[gp, i] = True
    pair = (sl[:, None] != sl[None, :]) & ~adjacent[sl[:, None], sl[None, :]]
    # Drop pairs already overlapping at the open pose or the mid-range pose (built-in model overlaps).
    for qref in (q_open, 0.5 * (hand.lower + hand.upper)):
        p_, r_ = fk(kin, jnp.zeros(3), jnp.eye(3), jnp.asarray(qref, jnp.float32))
        w = np.asarray(p_)[sl] + np.einsum("sij,sj->si", np.asarray(r_)[sl], sc)
        dist = np.linalg.norm(w[:, None] - w[None, :], axis=-1)
        pair &= dist > (sr[:, None] + sr[None, :])
    palm = hand.link_names.index(next(n for n in hand.link_names if n.split(":")[-1].endswith("palm")))
    palm_pts = hand.surface_points[hand.surface_link == palm] @ rot[palm].T + pos[palm]
    palm_centre = palm_pts.mean(0)
    tips = [li for li, n in enumerate(hand.link_names)
            if n.split(":")[-1].endswith("distal") and not n.split(":")[-1].startswith("th")]
    fa = pos[tips].mean(0) - palm_centre
    fa = fa - (fa @ pn) * pn
    fa = fa / np.linalg.norm(fa)
    close_joint, carried = closing_masks(kin, hand.joint_names)
    f = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return SynthHand(
        kin=kin,
        contact_local=f(contact_local),
        contact_link=jnp.asarray(contact_link),
        sphere_local=f(sc),
        sphere_radius=f(sr),
        sphere_link=jnp.asarray(sl),
        self_pairs=f(np.triu(pair, 1)),
        palm_centre=f(palm_centre),
        palm_normal=f(pn),
        contact_thumb=f([hand.link_names[li].split(":")[-1].startswith("th") for li in contact_link]),
        finger_axis=f(fa),
        close_joint=f(close_joint),
        carried=f(carried),
    )


def _safe_norm(v, axis=-1):
    return jnp.sqrt(jnp.maximum(jnp.sum(v * v, axis=axis), 1e-12))


def force_closure_energy(points: jax.Array, normals: jax.Array, centre: jax.Array,
                         forces: jax.Array | None = None) -> jax.Array:
    """Relaxed force closure of K contacts: |sum_k f_k n_k| + |sum_k f_k (p_k - centre) x n_k|.

    Args:
      points: (K, 3) contact positions, m.
      normals: (K, 3) unit surface normals at the contacts (outward or inward, consistently).
      centre: (3,) torque reference point, m.
      forces: (K,) normal-force magnitudes f_k (default: all 1).

    Returns:
      () net wrench magnitude of the normal forces (0 for an antipodal pinch through the centre).
    """
    if forces is not None:
        normals = normals * forces[:, None]
    force = jnp.sum(normals, axis=0)
    torque = jnp.sum(jnp.cross(points - centre, normals), axis=0)
    return _safe_norm(force) + _safe_norm(torque)


def energy_terms(sh: SynthHand, obj: SynthObject, qpos: jax.Array, contact_idx: jax.Array,
                 first_force: float = 1.0) -> dict[str, jax.Array]:
    """All energy terms of one grasp (see module docstring).

    Args:
      sh: synthesizer hand.
      obj: object in its own frame.
      qpos: (33,) grasp.
      contact_idx: (K,) int indices into the contact candidates.
      first_force: normal-force magnitude of contact 0 in E_fc (``EnergyWeights.fc_first_force``).

    Returns:
      dict of scalars: fc, dis, pen_hand, pen_obj, spen, joint.
    """
    if qpos.shape != (33,):
        raise ValueError(f"qpos: expected (33,), got {qpos.shape}")
    t, R, q = qpos33_to_pose(qpos)
    pos, rot = fk(sh.kin, t, R, q)
    cp = contact_points(sh, pos, rot, contact_idx)
    d, g = jax.vmap(jax.value_and_grad(lambda p: sdf_value(obj.sdf, p)))(cp)
    n = g / _safe_norm(g)[:, None]
    forces = jnp.ones(cp.shape[0], cp.dtype).at[0].set(first_force)
    fc = force_closure_energy(cp, n, obj.centre, forces)
    dis = jnp.sum(jnp.abs(d))
    return dict(fc=fc, dis=dis, **collision_terms(sh, obj, pos, rot, q))


def contact_points(sh: SynthHand, pos: jax.Array, rot: jax.Array, idx: jax.Array | None = None) -> jax.Array:
    """(K, 3) world positions of the contact candidates ``idx`` (all C when None) at link poses (L, 3), (L, 3, 3)."""
    local, link = (sh.contact_local, sh.contact_link) if idx is None else (sh.contact_local[idx],
                                                                            sh.contact_link[idx])
    return pos[link] + jnp.einsum("kij,kj->ki", rot[link], local)


def collision_terms(sh: SynthHand, obj: SynthObject, pos: jax.Array, rot: jax.Array, q: jax.Array,
                    tolerance: float = 0.0) -> dict[str, jax.Array]:
    """The terms that keep a grasp physical, at link poses ``pos`` (L, 3), ``rot`` (L, 3, 3) and joints ``q``:
    ``pen_hand`` (hand surface points into the object), ``pen_obj`` (object points into the hand's sphere proxies),
    ``pen_sphere`` (the sphere proxies into the object, by its SDF), all counting only depth beyond ``tolerance``
    (m); ``spen`` (self-penetration of sphere pairs) and ``joint`` (limit violations, rad)."""
    hp, _ = link_points(sh.kin, pos, rot)
    pen_hand = jnp.sum(jax.nn.relu(-jax.vmap(lambda p: sdf_value(obj.sdf, p))(hp) - tolerance))
    sw = pos[sh.sphere_link] + jnp.einsum("sij,sj->si", rot[sh.sphere_link], sh.sphere_local)
    do = _safe_norm(obj.points[:, None, :] - sw[None, :, :])
    pen_obj = jnp.sum(jax.nn.relu(sh.sphere_radius[None, :] - do - tolerance))
    pen_sphere = jnp.sum(jax.nn.relu(sh.sphere_radius - jax.vmap(lambda p: sdf_value(obj.sdf, p))(sw) - tolerance))
    dss = _safe_norm(sw[:, None, :] - sw[None, :, :])
    spen = jnp.sum(sh.self_pairs * jax.nn.relu(sh.sphere_radius[:, None] + sh.sphere_radius[None, :] - dss))
    joint = jnp.sum(jax.nn.relu(q - sh.kin.upper) + jax.nn.relu(sh.kin.lower - q))
    return dict(pen_hand=pen_hand, pen_obj=pen_obj, pen_sphere=pen_sphere, spen=spen, joint=joint)


def grasp_energy(
    sh: SynthHand, obj: SynthObject, qpos: jax.Array, contact_idx: jax.Array, weights: EnergyWeights = EnergyWeights()
) -> jax.Array:
    """Total energy of one grasp (scalar); differentiable in ``qpos``. See `energy_terms`."""
    e = energy_terms(sh, obj, qpos, contact_idx, weights.fc_first_force)
    total = e["fc"] + weights.w_dis * e["dis"] + weights.w_pen * (e["pen_hand"] + e["pen_obj"])
    if weights.w_pen_sphere:  # static: an unused pen_sphere is dead code to XLA
        total = total + weights.w_pen_sphere * e["pen_sphere"]
    return total + weights.w_spen * e["spen"] + weights.w_joint * e["joint"]
