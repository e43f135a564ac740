"""Grasp-test protocols: one frozen dataclass of parameters, with named presets.

Both presets run the same procedure (``sdjax.sim._evaluate``):

1. **Squeeze.** Every finger joint (22, never WRJ2/WRJ1) whose motion moves a hand surface point lying within
   ``squeeze_contact_dist`` of the object moves by ``squeeze_delta`` rad in the sign of ``sum_i n_i^T J_i`` (the first
   step of Adam with lr ``squeeze_delta`` on the original loss ``sum ||p - (p + 0.2 n)||``). The result becomes the
   PD target of the hand; the scene runs ``settle_frames`` frames with no external load.
2. **Load.** For +x, -x, +y, -y, +z, -z in turn (no reset), an external force is applied to the object for
   ``phase_frames`` frames: ``force_per_volume * V`` N at the body origin (``scenediffuser``) or
   ``mass * gravity`` at the COM (``strict``).
3. **Verdict.** Success if the object's body origin moves less than ``max_displacement`` m in every phase (and, when
   ``max_init_penetration`` is set, the initial hand-object penetration does not exceed it).

Timestep: ``frame_dt / substeps``. MuJoCo contacts are soft while the squeeze drives kp = 400 fingers 0.5 rad past
contact (hundreds of N m), so contacts must be near-rigid: solref time constant 0.0034 s (about 2 timesteps at the
default 1/600 s = 10 substeps per 1/60 s frame) and solimp dmax 0.9999. With 4 Newton iterations the caged cylinder
of ``tests/test_sim_grasp.py`` went unstable (NaN) or was squeezed out; 20 iterations hold it. See
``test_timestep_choice_is_converged`` for the check against 1/1200 s.

Solver iterations are not a free speed knob: on the 32-grasp set of ``evals/bench_grasp_eval.py``, C MuJoCo verdicts
with 8 / 4 / 2 Newton iterations equal those with 20 for 90.6 / 46.9 / 28.1 % of grasps (scenediffuser; success
0.72 -> 0.62 / 0.19 / 0.00) and 100 / 81 / 81 % (strict), measured by ``python evals/grasp_solver_sweep.py --n 32
--settings 10:20:10,10:8:10,10:4:10,10:2:10``. Both
backends therefore keep 20 iterations (MJX reads them from the same compiled model; its Newton loop stops early once
every grasp of the batch has converged). The line search is cheaper to cut: ``python evals/grasp_solver_sweep.py --n 64
--settings 10:20:10,10:20:4,10:8:4,10:4:4,5:20:10,5:8:4`` (``docs/results/grasp_solver_sweep.json``) gives verdicts
identical to 10 line-search iterations for all 64 grasps with 4 (both protocols), so the presets use 4; 8 Newton
iterations keep 98.4 % (scenediffuser) / 100 % (strict), 5 substeps 92.2 % / 90.6 %, 4 iterations 54.7 % / 81.2 %.
The set is borderline by construction: C MuJoCo at 10 vs 20 substeps agrees on only 82.8 % of its scenediffuser
verdicts (``docs/results/grasp_solver_sweep_substeps.json``), the same level as the MJX (float32) vs C MuJoCo
(float64) agreement.

On synthesized candidates (the first 16 of each object of ``assets/grasps_small``, 128 grasps,
``evals/grasp_solver_sweep.py --dataset``; ``docs/results/grasp_solver_sweep_dataset.json``) the verdicts are not
converged in the timestep either: success 0.14 / 0.23 / 0.23 / 0.27 / 0.32 at 3 / 4 / 5 / 10 / 20 substeps, and
verdicts equal to 10 substeps' for 0.73 / 0.75 / 0.81 / 1 / 0.83; 40 substeps reach 0.42, equal to 20 substeps' for
0.87 (``..._dataset_fine.json``). Most changed verdicts are grasps that hold the object (< 1 cm) at one step size
and let it go (> 3 cm) at the other: marginal grasps, whose outcome is bimodal. Fixing the contact time constant at
8.4 ms for every timestep (``scenediffuser:solref=0.0084/1``, ``..._dataset_soft.json``) leaves the same trend
(0.21 / 0.26 / 0.33 / 0.42 at 4 / 5 / 10 / 20), so it is not MuJoCo's 2-timestep clamp of the contact stiffness.
Coarser steps are therefore not a free speed-up (a variant such as ``"scenediffuser:substeps=4"``, see
``get_protocol``, changes a quarter of these verdicts), and 10 substeps stays the preset. MJX suffers more: on the
64-grasp bench set, 4 substeps ran MJX 2.5x faster on the CPU but passed 0.20 of the grasps against C MuJoCo's 0.67,
agreeing with it on 0.50 (``docs/results/bench_grasp_variants_cpu.json``; 0.91 at 10 substeps in the same run).

Friction. MuJoCo's friction constraints are soft, so an object squeezed between fingers driven 0.5 rad past contact
creeps along them and is pushed out, where PhysX's friction sticks. With MuJoCo's noslip post-solver
(``noslip_iterations=10``) the same 128 candidates pass 0.41 / 0.60 / 0.73 / 0.76 at 10 / 20 / 40 / 80 substeps
(against 0.27 / 0.32 / 0.42 without), and elliptic cones with ``impratio=3`` reach 0.59 at 40 and 80
(``docs/results/grasp_friction_sweep*.json``). ``SCENEDIFFUSER_RIGID`` (40 substeps + noslip) is that converged,
sticking-friction test, four times the steps. MJX has no noslip solver of its own; its backend runs
``sdjax.sim._mjx_noslip``, the same rule on the contacts that carry force.
"""

from __future__ import annotations

import dataclasses

DIRECTIONS = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0))
DIRECTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclasses.dataclass(frozen=True)
class GraspProtocol:
    """Parameters of the grasp test (all SI: m, s, N, rad).

    Attributes:
      name: preset name, recorded in results.
      friction: sliding friction coefficient of every hand-object contact pair (condim 3).
      lin_damping: object linear damping rate (1/s), applied as force ``-lin_damping * m * v_com``.
      ang_damping: object angular damping rate (1/s), applied as torque ``-ang_damping * I_world @ w``.
      load: ``"push"`` (force ``force_per_volume * V`` at the body origin) or ``"gravity"`` (``m * gravity`` at COM).
      force_per_volume: N/m^3, for ``load="push"``.
      gravity: m/s^2, for ``load="gravity"``.
      settle_frames: frames after the squeeze before the first load phase.
      phase_frames: frames per load direction.
      frame_dt: s per frame (1/60 as in IsaacGym).
      substeps: MuJoCo steps per frame.
      max_displacement: m, pass threshold on the body-origin displacement per phase.
      max_init_penetration: m or None; grasps whose initial penetration exceeds it fail.
      squeeze_delta: rad moved by each contacting finger joint (Adam lr of the original).
      squeeze_contact_dist: m, hand points closer than this to an object point count as contacts.
      kp: N m/rad (N/m for slides), PD stiffness on all 30 hand DoF (position actuators).
      kd: joint damping (N m s/rad), the PD's derivative term.
      armature: kg m^2 added to every hand DoF.
      solref: contact solref (timeconst s, dampratio).
      solimp: contact solimp.
      iterations: constraint-solver (Newton) iterations; kept small so MJX runs fast.
      ls_iterations: line-search iterations.
      cone: friction cone of the contact constraints, ``"pyramidal"`` or ``"elliptic"`` (MuJoCo's ``opt.cone``).
      impratio: ratio of frictional to normal constraint impedance (MuJoCo's ``opt.impratio``; with ``elliptic``
        cones, values above 1 make friction stiffer, so a held object creeps less under a steady load).
      noslip_iterations: iterations of MuJoCo's noslip post-solver, which removes the slip that soft friction
        constraints allow. C MuJoCo runs its own; MJX has none, so the MJX backend runs ``sdjax.sim._mjx_noslip``
        (the same Gauss-Seidel rule, pyramidal cones only, over the ``mjx_noslip_contacts`` contacts with the
        largest normal force); MuJoCo Warp (``mjx_impl="warp"``) refuses it.
      mjx_float64: run the MJX backend in float64 (``jax.enable_x64``) instead of float32. ``strict`` needs it: with
        no object damping, float32 MJX goes non-finite on every unperturbed grasp of the ``bench_grasp_eval.py`` set
        that C MuJoCo (float64) holds, and float64 MJX holds them too (``tests/test_sim_mjx.py``).
      mjx_max_geom_pairs: MJX only (C MuJoCo has its own broadphase): per collision group (one object piece x one
        hand geom type), only this many hand-piece pairs with the nearest bounding spheres go through the narrow
        phase (MJX's ``max_geom_pairs`` numeric); -1 runs every pair.
      mjx_max_contacts: MJX only: the contact buffer keeps this many contacts, the deepest ones (MJX's
        ``max_contact_points`` numeric), so the constraint solver works on ``4 x`` this many rows instead of one
        set per pair; -1 keeps every pair's contacts. Contacts that are not touching add no force, so the caps
        change nothing while they exceed the touching contacts (``evals/grasp_contact_caps.py`` measures how many).
        Both are off in the presets: on the 2-core CPU (``docs/results/grasp_contact_caps.json``, 16 grasps per
        object) K = 64 ran 1.07-1.11x faster (736 -> 64 contacts on a 16-piece object: every verdict kept; 184 -> 64
        on a 4-piece one: 2 of 16 changed), G = 6 1.2-1.45x, changing up to 1 in 16; GPU figures are not measured
        (``evals/device/caps_h100.sh``).
      mjx_capsule_fallback: MJX only: compile the grasp programs with ``sdjax.sim._mjx_capsule``'s capsule-convex
        routine, which adds the hand-object contacts MJX's own routine misses (``evals/mjx_contact_coverage.py``);
        off in the presets until its verdicts are measured at scale.
      mjx_impl: MJX only: ``"jax"`` (MJX's JAX implementation) or ``"warp"`` (MuJoCo Warp through
        ``mjx.put_model(..., impl='warp')``, needs ``warp-lang``; ``sdjax.sim._mjx_warp``): the rollout runs in
        Warp, which collides like C MuJoCo (no missed capsule contacts), in float32 (``mjx_float64`` then applies to
        the initial stage only).
      mjx_warp_contacts: contact slots per grasp for ``mjx_impl="warp"`` (constraint rows: 4 per slot plus the
        joint limits); a grasp that needs more raises an error naming this field.
      mjx_noslip_contacts: MJX only, with ``noslip_iterations``: the contacts per grasp (largest normal force
        first) the noslip sweeps visit; a contact that carries no force cannot change, so this is exact while fewer
        contacts than this touch.
    """

    name: str = "scenediffuser"
    friction: float = 2.0
    lin_damping: float = 10.0
    ang_damping: float = 100.0
    load: str = "push"
    force_per_volume: float = 500.0
    gravity: float = 9.81
    settle_frames: int = 200
    phase_frames: int = 50
    frame_dt: float = 1.0 / 60.0
    substeps: int = 10
    max_displacement: float = 0.02
    max_init_penetration: float | None = None
    squeeze_delta: float = 0.5
    squeeze_contact_dist: float = 0.005
    kp: float = 400.0
    kd: float = 400.0
    armature: float = 0.01
    solref: tuple[float, float] = (0.0034, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.99, 0.9999, 0.0005, 0.5, 2.0)
    iterations: int = 20
    ls_iterations: int = 4
    cone: str = "pyramidal"
    impratio: float = 1.0
    noslip_iterations: int = 0
    mjx_float64: bool = False
    mjx_max_geom_pairs: int = -1
    mjx_max_contacts: int = -1
    mjx_capsule_fallback: bool = False
    mjx_impl: str = "jax"
    mjx_warp_contacts: int = 128
    mjx_noslip_contacts: int = 32

    def __post_init__(self):
        if self.load not in ("push", "gravity"):
            raise ValueError(f"load: expected 'push' or 'gravity', got {self.load!r}")
        for f in ("settle_frames", "phase_frames", "substeps", "iterations", "ls_iterations"):
            if int(getattr(self, f)) < 1 and not (f == "settle_frames" and getattr(self, f) == 0):
                raise ValueError(f"{f}: expected a positive integer, got {getattr(self, f)!r}")
        for f in ("mjx_max_geom_pairs", "mjx_max_contacts"):
            if int(getattr(self, f)) < 1 and getattr(self, f) != -1:
                raise ValueError(f"{f}: expected a positive integer or -1 (no cap), got {getattr(self, f)!r}")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone: expected 'pyramidal' or 'elliptic', got {self.cone!r}")
        if self.impratio <= 0 or int(self.noslip_iterations) < 0:
            raise ValueError(f"impratio must be > 0 and noslip_iterations >= 0, got {self.impratio!r}, "
                             f"{self.noslip_iterations!r}")
        if self.mjx_impl not in ("jax", "warp"):
            raise ValueError(f"mjx_impl: expected 'jax' or 'warp', got {self.mjx_impl!r}")
        for f in ("mjx_warp_contacts", "mjx_noslip_contacts"):
            if int(getattr(self, f)) < 1:
                raise ValueError(f"{f}: expected a positive integer, got {getattr(self, f)!r}")
        if self.frame_dt <= 0 or self.max_displacement <= 0 or self.friction < 0:
            raise ValueError(f"frame_dt, max_displacement must be > 0 and friction >= 0, got {self}")

    @property
    def timestep(self) -> float:
        """MuJoCo timestep (s)."""
        return self.frame_dt / self.substeps

    @property
    def num_frames(self) -> int:
        """Total frames: settle + 6 load phases."""
        return self.settle_frames + len(DIRECTIONS) * self.phase_frames


SCENEDIFFUSER = GraspProtocol()
"""Faithful port of SceneDiffuser's IsaacGym test (reference 4.6)."""

STRICT = GraspProtocol(
    name="strict",
    friction=1.0,
    lin_damping=0.0,
    ang_damping=0.0,
    load="gravity",
    gravity=9.81,
    max_init_penetration=0.005,
    mjx_float64=True,
)
"""Gravity 9.81 m/s^2 along each of the 6 directions in turn, friction 1, no artificial damping, <= 5 mm penetration."""

SCENEDIFFUSER_RIGID = dataclasses.replace(SCENEDIFFUSER, name="scenediffuser_rigid", substeps=40, noslip_iterations=10)
"""``scenediffuser`` with PhysX-like sticking friction: 40 substeps (1/2400 s) and MuJoCo's noslip post-solver (10
iterations). The preset's verdicts are not converged in the timestep, and MuJoCo's soft friction lets a squeezed object
creep out where PhysX's holds it; see "Friction model vs timestep" in ``docs/performance.md``. C MuJoCo runs its own
noslip; the MJX backend runs ``sdjax.sim._mjx_noslip`` (MJX has none), measured in "Sticking friction in MJX"."""

PRESETS = {"scenediffuser": SCENEDIFFUSER, "strict": STRICT, "scenediffuser_rigid": SCENEDIFFUSER_RIGID}


def get_protocol(name_or_protocol: str | GraspProtocol) -> GraspProtocol:
    """Return a preset by name, a preset with overrides, or pass a ``GraspProtocol`` through.

    A string is ``PRESET`` (``"scenediffuser"`` / ``"strict"``) or ``PRESET:FIELD=VALUE[:FIELD=VALUE...]``, e.g.
    ``"scenediffuser:substeps=4:mjx_max_geom_pairs=6"``: the preset with those ``GraspProtocol`` fields replaced
    (numbers and booleans parsed by the field's type; ``solref`` / ``solimp`` as ``/``-separated numbers, e.g.
    ``solref=0.004/1``). The returned protocol's ``name`` is the whole spec, so results record the variant.
    """
    if isinstance(name_or_protocol, GraspProtocol):
        return name_or_protocol
    base, *overrides = str(name_or_protocol).split(":")
    try:
        preset = PRESETS[base]
    except KeyError:
        raise ValueError(f"protocol: expected one of {sorted(PRESETS)} (optionally followed by :FIELD=VALUE "
                         f"overrides), got {name_or_protocol!r}") from None
    if not overrides:
        return preset
    fields = {f.name: f for f in dataclasses.fields(GraspProtocol)}
    changes = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or key not in fields or key == "name":
            raise ValueError(f"protocol {name_or_protocol!r}: override {item!r} must be FIELD=VALUE with FIELD one "
                             f"of {sorted(k for k in fields if k != 'name')}")
        changes[key] = _parse_field(key, getattr(preset, key), text, name_or_protocol)
    return dataclasses.replace(preset, name=str(name_or_protocol), **changes)


def _parse_field(key: str, default, text: str, spec: str):
    """One override value, typed like the preset's value of that field."""
    try:
        if isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text.lower() in ("true", "1")
        if isinstance(default, tuple):
            vals = tuple(float(x) for x in text.split("/"))
            if len(vals) != len(default):
                raise ValueError(text)
            return vals
        if default is None or isinstance(default, float):
            return None if text.lower() == "none" else float(text)
        if isinstance(default, int):
            return int(text)
        return text
    except ValueError:
        raise ValueError(f"protocol {spec!r}: cannot read {key}={text!r} (the preset has {key}={default!r})") from None
