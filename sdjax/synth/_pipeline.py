"""Dataset-pipeline settings, presets, object keys and per-object shards (the run itself: ``sdjax.synth._rounds``).

``sdjax.synth`` sits above ``sdjax.sim`` (it calls the grasp test to filter candidates); nothing below imports it.

Every candidate is tested with protocol ``scenediffuser`` (the filter) and, per ``strict_on``, ``strict`` (stored
too), until ``per_object`` candidates of the object passed the filter or ``max_candidates`` were tried (restarts =
new candidates from fresh palm-facing initialisations). Randomness: object ``name`` gets the key
``fold_in(key(seed), crc32(name))`` and its candidate ``c`` ``fold_in(fold_in(that, c // batch), c % batch)``, so
an object's candidates do not depend on which other objects run, on their order, or on resuming. C MuJoCo is
deterministic, so with it the whole dataset is a function of (seed, preset, flags).

Each object's candidates so far live in ``DIR/parts/<object>.npz`` (rewritten atomically after every round); a
resumed run continues the shards made with the same settings hash.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import zlib
from pathlib import Path
import jax
import numpy as np

from sdjax.synth._energy import EnergyWeights
from sdjax.synth._optimize import SynthConfig

__all__ = ["PipelineConfig", "ObjectShard", "PRESETS", "SHORT_SCHEDULE", "object_key", "save_shard", "load_shard",
           "shard_path", "settings_hash"]


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Dataset-pipeline settings (host side; ``synth`` is the jitted optimiser's static config).

    Attributes:
      objects: library object names (``sdjax.data.objects``).
      per_object: target number of candidates passing protocol ``scenediffuser`` per object.
      batch: candidates per synthesis batch (one compiled program per batch size).
      max_candidates: candidate budget per object (the object stops short of ``per_object`` when it runs out).
      seed: base seed.
      sim_backend: "mujoco" (C MuJoCo process pool) or "mjx".
      workers: processes for the mujoco backend (None: all cores).
      strict_on: "all" (strict verdict for every candidate) or "validated" (only for candidates passing the filter;
        the others get False, which then means "not tested", and the metadata says so).
      hand: hand model name (``sdjax.robots.load_hand``).
      contact_points_per_link: surface points per link used by the energy's hand-into-object term.
      surface_source: which hand geoms those points (and the contact candidates) are sampled from: ``"visual"``
        (the visual meshes) or ``"collision"`` (the collision geoms the physics test touches with, which are
        fatter on the Adroit hand, so the energy sees the penetration the simulator will resolve).
      object_points: object surface points used by the object-into-hand term.
      synth: optimiser settings.
      weights: energy weights.
      allocation: "fixed" (``round_size`` new candidates per unfinished object and round) or "adaptive" (one piece
        bucket per round gets ``chunk`` rows, shared by need; see ``sdjax.synth._rounds``).
      chunk: rows per MJX physics batch (stream slots) and per synthesis call under the adaptive allocation.
      mjx_stream: run the MJX filter as the early-exit stream (``sdjax.sim._mjx_stream``) instead of full rollouts.
      mjx_impl: the MJX filter's implementation (``GraspProtocol.mjx_impl``): ``"jax"`` or ``"warp"`` (MuJoCo Warp;
        full rollouts, no early-exit stream).
      filter_protocol: the filter's grasp-test protocol: ``"scenediffuser"``, ``"scenediffuser_rigid"`` (four times
        the steps; MJX runs its noslip through ``sdjax.sim._mjx_noslip``) or a variant of either,
        ``"scenediffuser:FIELD=VALUE..."`` (``sdjax.sim.get_protocol``), e.g. ``"scenediffuser:substeps=4"``; part of
        the settings hash, since it changes verdicts. ``success_scenediffuser`` then holds that variant's verdicts.
      round_size: new candidates per unfinished object and round under the fixed allocation (None: ``batch``).
        Candidate keys are blocked by ``batch`` whatever the round size, so a small round size runs the same
        candidates in shorter rounds (a CPU run of a GPU preset that saves, and can be stopped, every few minutes).
        Synthesis calls stay ``batch`` rows (padded) so the candidates are the same bits whatever the round size;
        a round of ``round_size`` x objects well below ``batch`` pays for the padding.
      pipeline: C MuJoCo filter only: synthesize round k + 1 on the accelerator while round k's physics runs on the
        process pool, so the two overlap. Round k + 1 is allocated before round k's verdicts are in, so an object
        may get one round more than it needed (never past ``max_candidates``); the candidates stay those of the
        object's key sequence, only the prefix can be one round longer. Not part of the settings hash.
    """

    objects: tuple[str, ...] = ()
    per_object: int = 20
    batch: int = 32
    max_candidates: int = 512
    seed: int = 0
    sim_backend: str = "mujoco"
    workers: int | None = None
    strict_on: str = "all"
    hand: str = "shadowhand"
    contact_points_per_link: int = 16
    object_points: int = 256
    surface_source: str = "visual"
    synth: SynthConfig = SynthConfig()
    weights: EnergyWeights = EnergyWeights()
    allocation: str = "fixed"
    chunk: int = 1024
    mjx_stream: bool = True
    round_size: int | None = None
    mjx_impl: str = "jax"
    filter_protocol: str = "scenediffuser"
    pipeline: bool = True

    def __post_init__(self):
        if self.round_size is not None and self.round_size < 1:
            raise ValueError(f"round_size must be >= 1 or None, got {self.round_size}")
        if self.per_object < 1 or self.batch < 1 or self.max_candidates < 1 or self.chunk < 1:
            raise ValueError(f"per_object, batch, max_candidates, chunk must be >= 1, got {self.per_object}, "
                             f"{self.batch}, {self.max_candidates}, {self.chunk}")
        if self.allocation not in ("fixed", "adaptive"):
            raise ValueError(f"allocation: expected 'fixed' or 'adaptive', got {self.allocation!r}")
        if self.sim_backend not in ("mujoco", "mjx"):
            raise ValueError(f"sim_backend: expected 'mujoco' or 'mjx', got {self.sim_backend!r}")
        if self.mjx_impl not in ("jax", "warp"):
            raise ValueError(f"mjx_impl: expected 'jax' or 'warp', got {self.mjx_impl!r}")
        if self.filter_protocol.split(":")[0] not in ("scenediffuser", "scenediffuser_rigid"):
            raise ValueError(f"filter_protocol: expected 'scenediffuser', 'scenediffuser_rigid' or a variant "
                             f"'scenediffuser:FIELD=VALUE...', got {self.filter_protocol!r}")
        from sdjax.sim import get_protocol

        get_protocol(self.filter_protocol)  # a bad override raises here, naming it
        if self.strict_on not in ("all", "validated"):
            raise ValueError(f"strict_on: expected 'all' or 'validated', got {self.strict_on!r}")
        if self.surface_source not in ("visual", "collision"):
            raise ValueError(f"surface_source: expected 'visual' or 'collision', got {self.surface_source!r}")

    def replace(self, **kw) -> "PipelineConfig":
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("synth", "weights")}
        d["objects"] = list(self.objects)
        d["synth"] = {f.name: getattr(self.synth, f.name) for f in dataclasses.fields(self.synth)}
        d["weights"] = {f.name: getattr(self.weights, f.name) for f in dataclasses.fields(self.weights)}
        return d


# Optimiser settings tuned for short runs (see docs/data.md, "Synthesized dataset"): DexGraspNet's schedule
# (T0 = 18, switch 0.5) is meant for 6000 steps; in a few hundred steps it is a random walk.
# Measured on contactdb+cube_medium, 32 candidates, 120-150 steps (scenediffuser pass rate): uniform contacts 0 %,
# thumb opposition 0 %, + joints half closed 12-34 %, + 5 contacts 62 % (docs/data.md).
SHORT_SCHEDULE = SynthConfig(num_steps=120, num_contacts=5, step_size=0.005, step_decay=0.95, step_period=20,
                             temperature=2.0, temp_decay=0.9, temp_period=10, switch_prob=0.1, joint_open=0.5,
                             thumb_opposition=True)

_SMALL_OBJECTS = ("contactdb+cube_medium", "contactdb+cube_small", "contactdb+cylinder_small",
                  "contactdb+pyramid_medium", "ycb+rubiks_cube", "ycb+tuna_fish_can", "ycb+gelatin_box",
                  "ycb+foam_brick")


def _presets() -> dict[str, PipelineConfig]:
    from sdjax.data.objects import list_objects

    return {
        "small": PipelineConfig(objects=_SMALL_OBJECTS, per_object=20, batch=32, max_candidates=256,
                                strict_on="validated", contact_points_per_link=8, object_points=128,
                                synth=SHORT_SCHEDULE),
        # On top of SHORT_SCHEDULE, from evals/synth_probe.py (docs/data.md, "Large objects are the hard part"):
        # the palm starts at the object's supporting plane, the fingers start more open (0.35 of their range) and
        # are closed onto the object after the optimisation, and the energy's hand points are those of the
        # collision geoms the physics test touches with.
        "multidex_like": PipelineConfig(objects=tuple(list_objects("all")), per_object=200, batch=1024,
                                        max_candidates=16384, sim_backend="mjx", allocation="adaptive",
                                        chunk=2048, strict_on="validated", surface_source="collision",
                                        synth=dataclasses.replace(SHORT_SCHEDULE, num_steps=300,
                                                                  init_distance="support", joint_open=0.35,
                                                                  close_steps=80)),
    }


class _LazyPresets(dict):
    def _fill(self):
        if not dict.__len__(self):
            dict.update(self, _presets())

    def __getitem__(self, k):
        self._fill()
        if k not in dict.keys(self):
            raise ValueError(f"unknown preset {k!r}; expected one of {sorted(dict.keys(self))}")
        return dict.__getitem__(self, k)

    def __contains__(self, k):
        self._fill()
        return dict.__contains__(self, k)

    def keys(self):
        self._fill()
        return dict.keys(self)

    def __iter__(self):
        self._fill()
        return dict.__iter__(self)


PRESETS: dict[str, PipelineConfig] = _LazyPresets()
"""Named pipeline settings: ``small`` (8 seen objects x 20, CPU minutes) and ``multidex_like`` (58 x 200, GPU)."""


@dataclasses.dataclass(frozen=True)
class ObjectShard:
    """All candidates of one object (object frame, identity object rotation).

    Attributes:
      name: library object name.
      qpos: (N, 33) candidates. energy: (N,) final energy. success_scenediffuser, success_strict: (N,) bool.
      init_penetration: (N,) m, simulator initial penetration (scenediffuser scene).
      strict_tested: (N,) bool, whether the strict verdict was computed.
      batches: number of synthesis rounds the object took part in. synth_s, sim_s: wall seconds spent in synthesis and physics.
      settings: settings hash the shard was made with.
    """

    name: str
    qpos: np.ndarray
    energy: np.ndarray
    success_scenediffuser: np.ndarray
    success_strict: np.ndarray
    init_penetration: np.ndarray
    strict_tested: np.ndarray
    batches: int
    synth_s: float
    sim_s: float
    settings: str

    @property
    def num_validated(self) -> int:
        return int(self.success_scenediffuser.sum())


def object_key(seed: int, name: str) -> jax.Array:
    """The object's base key: ``fold_in(key(seed), crc32(name))`` (stable across runs and object orders)."""
    return jax.random.fold_in(jax.random.key(int(seed)), zlib.crc32(name.encode()) & 0x7FFFFFFF)


# Settings added after datasets were made, at the values that reproduce the earlier behaviour exactly: left out of
# the hash at these values, so shards made before the option existed stay valid (any other value is hashed).
# Group "" holds top-level PipelineConfig fields.
_NEUTRAL = {
    "": {"surface_source": "visual", "filter_protocol": "scenediffuser"},
    "synth": {"init_distance": "radius", "init_roll": "uniform", "close_steps": 0, "close_step": 0.02,
              "close_margin": 0.002},
    "weights": {"fc_first_force": 1.0, "w_pen_sphere": 0.0},
}


def settings_hash(cfg: PipelineConfig) -> str:
    """Hash of everything that changes an object's candidate sequence or its verdicts: not the object list, the
    worker count, the round sizes or the stopping rule (per_object, max_candidates), which only decide how long a
    prefix of the sequence each object gets, so a finished dataset can be extended with ``--resume``; nor the
    physics backend (MJX and C MuJoCo verdicts agree to about 0.9, see ``sdjax.sim``)."""
    d = cfg.to_dict()
    for k in ("objects", "workers", "sim_backend", "allocation", "chunk", "per_object", "max_candidates",
              "mjx_stream", "round_size", "mjx_impl", "pipeline"):
        d.pop(k)
    for group, fields in _NEUTRAL.items():
        sub = d[group] if group else d
        for k, v in fields.items():
            if sub[k] == v:
                sub.pop(k)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _safe(name: str) -> str:
    return name.replace("+", "__").replace("/", "_")


def shard_path(out_dir: str | os.PathLike, name: str) -> Path:
    return Path(out_dir) / "parts" / f"{_safe(name)}.npz"


def save_shard(path: str | os.PathLike, s: ObjectShard) -> Path:
    """Write a shard atomically (tmp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, name=np.asarray(s.name), qpos=s.qpos, energy=s.energy,
             success_scenediffuser=s.success_scenediffuser, success_strict=s.success_strict,
             init_penetration=s.init_penetration, strict_tested=s.strict_tested, batches=np.asarray(s.batches),
             synth_s=np.asarray(s.synth_s), sim_s=np.asarray(s.sim_s), settings=np.asarray(s.settings))
    os.replace(tmp, path)
    return path


def load_shard(path: str | os.PathLike) -> ObjectShard:
    with np.load(path, allow_pickle=False) as z:
        return ObjectShard(name=str(z["name"]), qpos=z["qpos"], energy=z["energy"],
                           success_scenediffuser=z["success_scenediffuser"].astype(bool),
                           success_strict=z["success_strict"].astype(bool), init_penetration=z["init_penetration"],
                           strict_tested=z["strict_tested"].astype(bool), batches=int(z["batches"]),
                           synth_s=float(z["synth_s"]), sim_s=float(z["sim_s"]), settings=str(z["settings"]))
