"""grasp_multidex: dexterous ShadowHand grasps conditioned on an object point cloud (SceneDiffuser's grasp task).

Trains on MultiDex when ``--data.data_dir`` points at the original layout (shadowhand*.pt + object_pcds_nors.pkl),
otherwise on sdjax's own synthesized MultiDex-like dataset (``--data.dataset``, written by ``sdjax-synth``).
Representation as in the released code: x = [t (3), q (24)] in the UR frame (hand rotation = identity, object cloud
rotated), min-max normalised; L1 loss, T = 100, PointNet++ on 2048 points, Adam 1e-4, batch 128.

Evaluation: 64 uniformly random SO(3) rotations for each unseen object (640 grasps), sampled with and without the
penetration guidance, back-transformed into the object frame and physics-tested (protocol ``scenediffuser``; also
``strict`` on request).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.config import DiffusionConfig, ExperimentConfig, ModelConfig, TrainConfig
from sdjax.tasks import grasp as task


@dataclasses.dataclass(frozen=True)
class GraspData:
    dataset: str = "runs/data/multidex_like/grasps.npz"  # sdjax grasp dataset (sdjax-synth output)
    data_dir: str = ""  # original MultiDex layout; when set it replaces `dataset`
    hand: str = "shadowhand"
    num_points: int = 2048
    only_success: bool = True  # train on physics-validated grasps only
    normalizer: str = "data"  # data (bounds from the training set + joint limits) | multidex (released constants)
    split: str = "multidex"  # multidex (48 seen / 10 unseen) | all
    objects: tuple = ()  # restrict to these objects (training); empty = the split's seen objects
    object_pcds: str = ""  # object_pcds_nors.pkl for training clouds; empty = beside the dataset, else the library
    # > 0: train only on grasps whose max hand-into-object depth is at most this many mm, by ``penetration_rule``
    max_penetration_mm: float = 0.0
    # the depth of max_penetration_mm: "sdf" (the object's signed distance field, grasp_penetration_sdf) or
    # "nearest_point" (the paper's metric, grasp_penetration). The nearest-point rule overstates the depth at the
    # edges of flat-faced objects: the shipped 4,690 validated grasps have a mean max depth of 23.5 mm by it and
    # 2.4 mm by the SDF, and a 10 mm limit by it drops 1,626 of them, every grasp of the pyramids and of
    # sub_train_lego_duplo, where the SDF drops 10 (evals/grasp_data_penetration.py). Checkpoints saved before this
    # field existed used nearest_point (LEGACY_DEFAULTS).
    penetration_rule: str = "sdf"
    # > 0: train only on grasps whose robustness label (the fraction of noisy re-tests that passed,
    # evals/grasp_robustness_labels.py) is at least this; validated grasps without a label are dropped
    min_robustness: float = 0.0
    # the label file; empty = robustness.npz beside the dataset
    robustness: str = ""


# what a checkpoint saved before a field existed was trained with (sdjax.train.with_legacy_defaults)
LEGACY_DEFAULTS = {"data.penetration_rule": "nearest_point"}

CONFIG = ExperimentConfig(
    name="grasp_multidex",
    task="grasp",
    diffusion=DiffusionConfig(steps=100, schedule="linear", loss="l1", t_sampling="half"),
    model=ModelConfig(d_x=27, horizon=1, encoder="pointnet2", attention="cross", use_position_embedding=False,
                      c_in=3, n_points=2048),
    train=TrainConfig(steps=20000, batch_size=128, lr=1e-4, log_every=100, ckpt_every=2000),
    data=GraspData(),
)

PRESETS = {
    # a few minutes on a 2-core CPU
    # d_model >= 256: GroupNorm(32) over a single token needs several channels per group
    "demo": {"train.steps": 600, "train.batch_size": 32, "model.d_model": 256, "model.nblocks": 1,
             "model.num_heads": 4, "model.dim_head": 64, "model.encoder": "pointnet", "model.encoder_width": 0.25,
             "model.num_tokens": 4, "model.n_points": 512, "data.num_points": 512, "train.log_every": 20,
             "train.ckpt_every": 200, "train.lr": 3e-4},
    # about an hour on a 2-core CPU (bound it with --train.time_limit_s): the demo network, twice as wide a
    # PointNet over 1024 points, a larger batch. Sampled from the weights' moving average: on one checkpoint (H200,
    # step 9,053, 2026-12-22) it gave 26.6 % unguided / 20.3 % guided success on the unseen objects against the raw
    # weights' 23.6 % / 15.8 % (docs/results/grasp_multidex_h200_{ema,raw}_step9053.json)
    "cpu": {"train.steps": 8000, "train.batch_size": 64, "model.d_model": 256, "model.nblocks": 1,
            "model.num_heads": 4, "model.dim_head": 64, "model.encoder": "pointnet", "model.encoder_width": 0.5,
            "model.num_tokens": 8, "model.n_points": 1024, "data.num_points": 1024, "train.log_every": 100,
            "train.ckpt_every": 500, "train.lr": 3e-4, "train.ema_decay": 0.999},
    # about one 10-minute GPU run: the H200 trained this network at 1,400 samples/s (11 steps/s at batch 128;
    # docs/results/grasp_train_h200_metrics.jsonl, 2026-12-20), so 6000 steps take about 9 minutes there.
    # Measured weaker than "cpu" at equal GPU time: trained side by side on one H100 for 420 s on the same grasps
    # (2026-12-22), "cpu" reached 31.4 % unguided success on the unseen objects, this one (lr 3e-4, 3,296 steps)
    # 9.4 % (docs/results_grasp.md, GPU device records), so evals/device/grasp_multidex_h100.sh trains "cpu"
    "h100": {"train.steps": 6000, "train.batch_size": 128, "train.ckpt_every": 1500, "train.ema_decay": 0.999},
}

# Ablations of appendix Tables A1-A3 (one command each: sdjax-train --exp grasp_multidex --preset ablate_pointnet ...)
for _enc in ("pointnet", "pointnet2"):
    PRESETS[f"ablate_{_enc}"] = {"model.encoder": _enc}
PRESETS["ablate_selfattn"] = {"model.attention": "self"}
for _T in (30, 100, 500, 1000):
    PRESETS[f"ablate_T{_T}"] = {"diffusion.steps": _T}


# ------------------------------------------------------------------------------------------------------------------
# data
# ------------------------------------------------------------------------------------------------------------------


def _split_objects(split: str) -> tuple[list[str], list[str]]:
    from sdjax.data import objects

    if split == "all":
        names = objects.list_objects("all")
        return names, names
    return objects.list_objects("seen"), objects.list_objects("unseen")


DEFAULT_DATASET = GraspData.dataset
# The validated grasps of the default dataset as far as it has been built, shipped in the repository (with its
# resumable shards) so that a fresh clone trains without synthesizing first; assets/grasps_multidex_like/README.md
SHIPPED_DATASET = Path(__file__).resolve().parents[1] / "assets" / "grasps_multidex_like" / "grasps.npz"


def resolve_dataset(dataset: str) -> Path:
    """The dataset file to read: ``dataset`` itself, except that the default path, when nothing was built there,
    falls back to the shipped ``assets/grasps_multidex_like/grasps.npz`` (``load_grasps`` says so on stderr)."""
    path = Path(dataset)
    if not path.exists() and dataset == DEFAULT_DATASET and SHIPPED_DATASET.exists():
        return SHIPPED_DATASET
    return path


def load_grasps(d: GraspData):
    """The configured grasps as an object-frame ``GraspDataset`` (verdicts all True for MultiDex)."""
    from sdjax.data import grasp_dataset as gd

    if d.data_dir:
        from sdjax.data import multidex

        md = multidex.load_multidex_dir(d.data_dir)
        return gd.make_grasp_dataset(md["qpos"], md["object_name"],
                                     success_scenediffuser=np.ones(len(md["qpos"]), bool))
    path = resolve_dataset(d.dataset)
    if path == SHIPPED_DATASET and d.dataset == DEFAULT_DATASET:
        print(f"grasp_multidex: {d.dataset} not built; training on the shipped {path}", file=sys.stderr)
    if not path.exists():
        raise FileNotFoundError(
            f"grasp dataset {path} not found. Build it with `sdjax-synth --preset multidex_like --out {path.parent}` "
            "(or `--preset small` for a CPU-sized one), or pass --data.data_dir with the original MultiDex files."
        )
    return gd.to_object_frame(gd.load_grasp_dataset(path))


@dataclasses.dataclass
class GraspTrainData:
    """TrainData: UR-frame x (B, 1, 27) normalised, and the object cloud rotated by R_o, a random 2048-subset."""

    x: np.ndarray  # (G, 27) normalised
    rot: np.ndarray  # (G, 3, 3) object rotation in the UR frame
    obj_index: np.ndarray  # (G,)
    clouds: np.ndarray  # (O, 4096, 3)
    num_points: int
    normalizer: task.GraspNormalizer = None
    object_names: tuple = ()

    def metadata(self) -> dict:
        x27 = np.asarray(self.normalizer.denormalize(jnp.asarray(self.x)))
        return {"normalizer": self.normalizer.to_dict(), "train_objects": list(self.object_names),
                "grasps": int(len(self.x)), "joint_mean": x27[:, 3:].mean(0).tolist(),
                "joint_std": x27[:, 3:].std(0).tolist()}

    def with_normalizer(self, normalizer: dict) -> "GraspTrainData":
        """The same grasps normalised by ``normalizer`` (a ``GraspNormalizer.to_dict()``, e.g. the one a checkpoint
        was trained with, for fine-tuning it); values may then fall slightly outside [-1, 1]."""
        norm = task.GraspNormalizer.from_dict(normalizer)
        x27 = self.normalizer.denormalize(jnp.asarray(self.x))
        return dataclasses.replace(self, x=np.asarray(norm.normalize(x27), np.float32), normalizer=norm)

    def batch(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        i = rng.integers(0, len(self.x), size=batch_size)
        n_all = self.clouds.shape[1]
        sel = np.argsort(rng.random((batch_size, n_all)), axis=1)[:, : self.num_points]
        pts = np.take_along_axis(self.clouds[self.obj_index[i]], sel[..., None], axis=1)
        pts = pts @ np.swapaxes(self.rot[i], 1, 2)  # R p per point (a batched matmul: np.einsum took 1.6x as long, evals/bench_train_input.py)
        return {"x": self.x[i][:, None, :].astype(np.float32), "points": pts.astype(np.float32)}


def _pcds_file(d: GraspData) -> Path | None:
    cands = [Path(d.object_pcds)] if d.object_pcds else []
    beside = Path(d.data_dir) if d.data_dir else resolve_dataset(d.dataset).parent
    cands += [beside / "object_pcds_nors.pkl"]
    return next((c for c in cands if c.exists()), None)


def training_cloud(d: GraspData, name: str) -> np.ndarray:
    """(4096, 3) object-frame surface points of ``name``: from the dataset's object_pcds_nors.pkl when present
    (the original layout; no meshes needed), else from the object library."""
    from sdjax.data import objects

    f = _pcds_file(d)
    if f is not None:
        pcds = _read_pcds(str(f))
        if name in pcds:
            return np.asarray(pcds[name][:4096, :3])
    return objects.get_surface(name)[0]


@functools.lru_cache(maxsize=4)
def _read_pcds(path: str) -> dict:
    from sdjax.data import multidex

    return multidex.read_object_pcds(path)


def make_normalizer(d: GraspData, x27: np.ndarray):
    from sdjax.robots import load_hand

    if d.normalizer == "multidex":
        return task.multidex_normalizer()
    hand = load_hand(d.hand)
    return task.normalizer_from_data(x27[:, :3], hand.lower, hand.upper)


PENETRATION_RULES = ("sdf", "nearest_point")


def training_penetration_mm(d: GraspData, ds, rows: np.ndarray, rule: str | None = None) -> np.ndarray:
    """(G,) max depth (mm) of the hand's surface points inside the object for the grasps of ``ds`` selected by the
    boolean mask ``rows``, in the object frame, by ``rule`` (default ``d.penetration_rule``): ``"sdf"``
    (:func:`grasp_penetration_sdf`) or ``"nearest_point"`` (:func:`grasp_penetration`, the library's object points);
    +inf for the rows not selected."""
    from sdjax.robots import build_kinematics, load_hand

    rule = d.penetration_rule if rule is None else rule
    if rule not in PENETRATION_RULES:
        raise ValueError(f"data.penetration_rule: expected one of {PENETRATION_RULES}, got {rule!r}")
    out = np.full(len(ds.qpos), np.inf)
    sel = np.flatnonzero(rows)
    names = ds.object_name[sel]
    kin = build_kinematics(load_hand(d.hand))
    fn = grasp_penetration_sdf if rule == "sdf" else grasp_penetration
    out[sel] = 1000.0 * fn(kin, ds.qpos[sel], names, sorted(set(names.tolist())))
    return out


def robustness_path(d: GraspData) -> Path:
    """The robustness label file of ``d``: ``d.robustness``, else ``robustness.npz`` beside the dataset."""
    if d.robustness:
        return Path(d.robustness)
    return (Path(d.data_dir) if d.data_dir else resolve_dataset(d.dataset).parent) / "robustness.npz"


def training_robustness(d: GraspData, ds) -> np.ndarray:
    """(G,) robustness label of each grasp of ``ds`` from ``robustness_path(d)``; -1 where a grasp has none."""
    from sdjax.data import grasp_dataset as gd

    return gd.match_robustness(ds, gd.load_robustness(robustness_path(d)))


def training_rows(d: GraspData, ds) -> np.ndarray:
    """(G,) bool: the grasps of ``ds`` that training on ``d`` keeps (objects, validated, depth and robustness
    filters); raises when none is left."""
    seen, _ = _split_objects(d.split)
    keep_names = set(d.objects) if d.objects else set(seen)
    keep = np.isin(ds.object_name, list(keep_names))
    if d.only_success and ds.success_scenediffuser is not None:
        keep &= ds.success_scenediffuser
    if d.max_penetration_mm > 0 and keep.any():
        keep &= training_penetration_mm(d, ds, keep) <= d.max_penetration_mm
    if d.min_robustness > 0 and keep.any():
        keep &= training_robustness(d, ds) >= d.min_robustness
    if not keep.any():
        raise ValueError(f"no training grasps left after filtering (objects={sorted(keep_names)[:5]}..., "
                         f"only_success={d.only_success}, max_penetration_mm={d.max_penetration_mm}, "
                         f"penetration_rule={d.penetration_rule!r}, min_robustness={d.min_robustness})")
    return keep


def export_training_set(cfg: ExperimentConfig, out_dir) -> Path:
    """Write the grasps training on ``cfg`` keeps as a self-contained dataset: ``out_dir/grasps.npz`` (those rows,
    object frame) and ``out_dir/object_pcds_nors.pkl`` ((4096, 3) training clouds of their objects), so that a
    machine without the object library, or without the full dataset and its label files, trains on the same grasps
    with ``--data.dataset out_dir/grasps.npz`` and no filters. Returns the dataset path."""
    from sdjax.data import grasp_dataset as gd
    from sdjax.data import multidex

    d = cfg.data
    ds = load_grasps(d)
    keep = training_rows(d, ds)
    sub = gd.make_grasp_dataset(ds.qpos[keep], ds.object_name[keep], ds.object_rot_mat[keep],
                                success_scenediffuser=np.ones(int(keep.sum()), bool),
                                metadata={"exported_from": str(resolve_dataset(d.dataset)),
                                          "training_summary": training_summary(cfg)})
    out = Path(out_dir)
    path = gd.save_grasp_dataset(out / "grasps.npz", sub)
    names = sorted(set(sub.object_name.tolist()))
    multidex.write_object_pcds(out / "object_pcds_nors.pkl",
                               {n: training_cloud(d, n).astype(np.float32) for n in names})
    return path


def train_data(cfg: ExperimentConfig) -> GraspTrainData:
    from sdjax.data import grasp_dataset as gd

    d = cfg.data
    ds = load_grasps(d)
    keep = training_rows(d, ds)
    view = gd.ur_training_view(ds)
    x27, rot, obj_names = view["x"][keep], view["object_rot_mat"][keep], view["object_name"][keep]
    names = sorted(set(obj_names))
    norm = make_normalizer(d, x27)
    clouds = np.stack([training_cloud(d, n) for n in names]).astype(np.float32)
    lut = {n: i for i, n in enumerate(names)}
    obj_index = np.array([lut[n] for n in obj_names])
    xn = np.asarray(norm.normalize(jnp.asarray(x27, jnp.float32)))
    return GraspTrainData(xn, rot.astype(np.float32), obj_index, clouds, d.num_points, norm, tuple(names))


# ------------------------------------------------------------------------------------------------------------------
# sampling
# ------------------------------------------------------------------------------------------------------------------


def test_rotations(key: jax.Array, n: int, *, euler: bool = False) -> jax.Array:
    """(n, 3, 3) test-time object rotations: uniform on SO(3), or the original's Euler U[0, 2pi)^3 (``euler``)."""
    from sdjax.geometry import rotations

    fn = rotations.random_rotation_euler if euler else rotations.random_rotation
    return jax.vmap(fn)(jax.random.split(key, n))


def _sampling_inputs(cfg: ExperimentConfig, loaded, object_names: list[str], per_object: int, seed: int,
                     euler_rotations: bool):
    """What every sampling call of one seed shares: (normalizer, objects, rotations R (G, 3, 3), obj_index (G,),
    rotated clouds (G, N, 3), the sampling key)."""
    from sdjax.data import objects

    norm = task.GraspNormalizer.from_dict(loaded.meta["normalizer"]) if loaded.meta.get("normalizer") else (
        task.multidex_normalizer())
    objs = objects.get_objects(object_names)
    G = len(objs) * per_object
    k_rot, k_sample = jax.random.split(jax.random.PRNGKey(seed))
    R = test_rotations(k_rot, G, euler=euler_rotations)
    obj_index = jnp.repeat(jnp.arange(len(objs)), per_object)
    clouds = jnp.asarray(np.stack([o.points[: cfg.data.num_points] for o in objs]), jnp.float32)  # first N points
    points = jnp.einsum("gij,gnj->gni", R, clouds[obj_index])
    return norm, objs, R, obj_index, points, k_sample


def _penetration_guide(cfg: ExperimentConfig, objs, norm, *, scale, clip: float, original_frame: bool,
                       per_sample: bool = False):
    """The penetration guide (translation and wrist joints masked). ``per_sample``: scale 1 over the objective times
    the sample's own ``cond["guide_lambda"]``, which equals scale lambda (the clip acts after the scale), so one
    compiled sampler serves every lambda."""
    from sdjax import diffusion
    from sdjax.data.sdf import stack_sdf_grids
    from sdjax.robots import build_kinematics, load_hand

    objective = task.PenetrationObjective(build_kinematics(load_hand(cfg.data.hand)),
                                          stack_sdf_grids([o.sdf for o in objs]), norm, original_frame=original_frame)
    if per_sample:
        objective, scale = _PerSampleLambda(objective), 1.0
    return diffusion.Guide(objective, scale=scale, clip=clip, clip_order="after_scale",
                           dim_mask=task.GUIDED_DIMS[None, :])


@dataclasses.dataclass(frozen=True)
class ScoreGuidance:
    """Success guidance (``sdjax.synth.ScoreObjective``) beside the penetration guide: the scorer's logit, scale
    ``weight``, the scaled gradient clipped to ``clip`` per normalised dim, acting at timesteps t <= ``t_max``."""

    scorer: object  # sdjax.synth.GraspScorer
    weight: float
    t_max: int
    clip: float


def _score_guide(cfg: ExperimentConfig, object_names: list[str], norm, sg: ScoreGuidance):
    """The success guide of ``sg`` for these objects (every dim guided: the translation decides the contacts)."""
    from sdjax import diffusion
    from sdjax.synth import ScoreObjective

    objective = ScoreObjective(_synth_hand(cfg.data.hand), _synth_objects(tuple(object_names)), sg.scorer, norm)
    return diffusion.Guide(objective, scale=sg.weight, clip=sg.clip, clip_order="after_scale", t_max=sg.t_max)


@dataclasses.dataclass(frozen=True, eq=False)
class _PerSampleLambda:
    """``phi`` times the sample's lambda, ``cond["guide_lambda"]`` (); hashed by identity like the objective."""

    fn: object

    def __call__(self, x: jax.Array, cond: dict) -> jax.Array:
        return cond["guide_lambda"] * self.fn(x, cond)


def _grasps_from_x0(norm, x0, R, object_names: list[str], per_object: int, original_back_transform: bool) -> dict:
    """Sampled normalised UR-frame states x0 (G, 1, 27) -> the grasps dict (object-frame qpos (G, 33), names, R)."""
    x27 = norm.denormalize(x0[:, 0, :])
    qpos = jax.vmap(lambda x, r: task.back_transform(x, r, original_back_transform=original_back_transform))(x27, R)
    return {"qpos": np.asarray(qpos, np.float64), "object_name": np.repeat(np.array(object_names), per_object),
            "object_rot_mat": np.asarray(R)}


def _run_timed(call, timing: dict | None):
    """``call()`` run to completion. With ``timing``, it runs twice: ``compile_and_sample_s`` is the first call
    (compilation included), ``sample_s`` the second (steady state), whose result is returned."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(call())
    t1 = time.perf_counter()
    if timing is not None:
        out = jax.block_until_ready(call())
        timing["compile_and_sample_s"] = t1 - t0
        timing["sample_s"] = time.perf_counter() - t1
    return out


def sample_grasps(cfg: ExperimentConfig, loaded, object_names: list[str], per_object: int, *, guidance_scale: float,
                  seed: int = 0, euler_rotations: bool = False, clip: float = 0.1, original_frame: bool = False,
                  original_back_transform: bool = False, return_trajectory: bool = False, timing: dict | None = None,
                  clip_x0: float | None = 1.0, method: str = "ddpm", ddim_steps: int | None = None, eta: float = 0.0,
                  score_guidance: ScoreGuidance | None = None):
    """Sample ``per_object`` grasps for each object in one jitted call.

    ``clip_x0`` clips the predicted x0 to the normalised box at every step (default 1.0; None = the original, which
    never clips). ``method``: "ddpm" (all T steps, the original) or "ddim" (``ddim_steps`` steps, default T, noise
    ``eta``: 0 = deterministic). ``score_guidance``: success guidance beside the penetration guide, whenever that
    guide acts (``guidance_scale`` > 0). Returns a dict with ``qpos`` (G, 33) object-frame grasps, ``object_name`` (G,), ``object_rot_mat`` (G, 3, 3)
    and, with ``return_trajectory``, ``trajectory`` (G, T+1, 27) de-normalised UR-frame states.
    """
    from sdjax.sampling import make_sampler

    norm, objs, R, obj_index, points, k_sample = _sampling_inputs(cfg, loaded, object_names, per_object, seed,
                                                                  euler_rotations)
    guides = ()
    if callable(guidance_scale) or guidance_scale > 0:  # a callable = a lambda(t) schedule (appendix F)
        guides = (_penetration_guide(cfg, objs, norm, scale=guidance_scale, clip=clip, original_frame=original_frame),)
        if score_guidance is not None:
            guides += (_score_guide(cfg, object_names, norm, score_guidance),)
    sampler = make_sampler(loaded.module(), loaded.schedule, guides=guides, return_trajectory=return_trajectory,
                           clip_x0=clip_x0, **_method_kwargs(loaded, method, ddim_steps, eta))
    extra = {"obj_index": obj_index, "obj_rot": R}
    shape = (len(obj_index), 1, 27)
    out = _run_timed(lambda: sampler(points, extra, k_sample, shape), timing)
    x0, traj = out if return_trajectory else (out, None)
    res = _grasps_from_x0(norm, x0, R, object_names, per_object, original_back_transform)
    if traj is not None:
        res["trajectory"] = np.asarray(jnp.swapaxes(norm.denormalize(traj[:, :, 0, :]), 0, 1))
    return res


def _method_kwargs(loaded, method: str, ddim_steps: int | None, eta: float) -> dict:
    """``make_sampler``'s method arguments: DDIM's step count defaults to the model's T."""
    if method == "ddpm":
        return {"method": "ddpm"}
    return {"method": "ddim", "ddim_steps": int(ddim_steps or loaded.schedule.num_steps), "eta": float(eta)}


def sweep_program(sampler, G: int):
    """The guided sampler vmapped over lambda, jitted: ``run(lams (S,), points, extra, key) -> x0 (S, G, 1, 27)``.

    The clouds, the per-grasp inputs and the key are arguments, not values the traced function closes over: closed
    over, they become constants of the XLA program, and XLA then folds the PointNet++ encoder's sorts over them at
    compile time (on 2026-12-22 the H100 spent more than 380 s compiling a sweep of 640 grasps that way)."""

    def one(lam, points, extra, key):
        return sampler(points, {**extra, "guide_lambda": jnp.full((G,), lam)}, key, (G, 1, 27))

    return jax.jit(jax.vmap(one, in_axes=(0, None, None, None)))


def sample_grasps_sweep(cfg: ExperimentConfig, loaded, object_names: list[str], per_object: int, scales, *,
                        seed: int = 0, euler_rotations: bool = False, clip: float = 0.1, original_frame: bool = False,
                        original_back_transform: bool = False, timing: dict | None = None,
                        clip_x0: float | None = 1.0, method: str = "ddpm", ddim_steps: int | None = None,
                        eta: float = 0.0, score_guidance: ScoreGuidance | None = None) -> list[dict]:
    """:func:`sample_grasps` for several guidance scales (floats > 0) in one compiled program: the guided sampler
    vmapped over lambda, every scale with the same rotations and noise as ``sample_grasps`` of that ``seed``.

    Returns one grasps dict per scale, in order. ``timing`` receives ``compile_and_sample_s`` and ``sample_s`` of the
    whole call (all scales together).
    """
    from sdjax.sampling import make_sampler

    scales = [float(v) for v in scales]
    if not scales or min(scales) <= 0:
        raise ValueError(f"sample_grasps_sweep: expected guidance scales > 0, got {scales}")
    norm, objs, R, obj_index, points, k_sample = _sampling_inputs(cfg, loaded, object_names, per_object, seed,
                                                                  euler_rotations)
    guides = (_penetration_guide(cfg, objs, norm, scale=1.0, clip=clip, original_frame=original_frame,
                                 per_sample=True),)
    if score_guidance is not None:  # the same weight at every lambda
        guides += (_score_guide(cfg, object_names, norm, score_guidance),)
    sampler = make_sampler(loaded.module(), loaded.schedule, guides=guides, clip_x0=clip_x0,
                           **_method_kwargs(loaded, method, ddim_steps, eta))
    G = len(obj_index)
    extra = {"obj_index": obj_index, "obj_rot": R}
    run = sweep_program(sampler, G)
    lams = jnp.asarray(scales, jnp.float32)
    x0 = _run_timed(lambda: run(lams, points, extra, k_sample), timing)
    return [_grasps_from_x0(norm, x0[i], R, object_names, per_object, original_back_transform)
            for i in range(len(scales))]


def eval_objects(cfg: ExperimentConfig, objects) -> list[str]:
    """The objects to sample: ``objects`` as given, where ``seen`` / ``unseen`` (alone) stand for the split's
    training / test objects; None or empty = unseen."""
    seen, unseen = _split_objects(cfg.data.split)
    objects = list(objects or ["unseen"])
    if objects == ["seen"]:
        return list(seen)
    if objects == ["unseen"]:
        return list(unseen)
    return objects


def add_refine_arguments(parser) -> None:
    """The --refine-* flags of test-time refinement (sample, eval, evals/grasp_data_robustness.py)."""
    parser.add_argument("--refine-steps", type=int, default=0,
                        help="after sampling, refine each grasp by this many steps of a contact energy (pull the "
                             "fingers that lie within --refine-attract-mm of the object onto its surface, push the "
                             "hand out of it beyond --refine-tolerance-mm, stay near the sample; "
                             "sdjax.synth.refine_grasps); 0 = off, the original's raw samples")
    parser.add_argument("--refine-attract-mm", type=float, default=10.0,
                        help="--refine-steps: links whose nearest contact point is this close to the surface are "
                             "pulled onto it, mm")
    parser.add_argument("--refine-tolerance-mm", type=float, default=4.0,
                        help="--refine-steps: penetration depth left alone, mm (grasps that pass the physics test "
                             "typically sit a few mm deep in the mesh)")
    parser.add_argument("--refine-joints-only", action="store_true",
                        help="--refine-steps: move only the joints, not the hand's translation")
    parser.add_argument("--refine-fc-weight", type=float, default=0.0,
                        help="--refine-steps: weight of a force-closure term over the contact links (the net wrench "
                             "their squeeze would put on the object); 0 = off")
    parser.add_argument("--refine-score-weight", type=float, default=0.0,
                        help="--refine-steps: weight of the --rerank-scorer's logit in the refinement energy (the "
                             "descent raises the predicted chance of passing); needs --rerank-scorer (with "
                             "--rerank-k 1 it only refines); 0 = off")
    parser.add_argument("--refine-close-steps", type=int, default=0,
                        help="after the refinement, curl the fingers onto the object for up to this many 0.02 rad "
                             "steps (the synthesizer's kinematic closing); 0 = off")


def add_rerank_arguments(parser) -> None:
    """The --rerank-* flags: draw several candidates per requested grasp and keep the best by a learned scorer."""
    parser.add_argument("--rerank-scorer", default=None, metavar="NPZ",
                        help="a grasp scorer, e.g. the shipped assets/grasp_scorer_squeeze.npz (the better "
                             "reranker on the H100, docs/results_grasp.md) or assets/grasp_scorer.npz (write one with "
                             "evals/grasp_scorer.py --save-scorer): draw --rerank-k times the grasps asked for, "
                             "refine them if asked, and keep each object's --per-object best by the scorer's "
                             "predicted chance of passing the physics test (sdjax.synth.GraspScorer); off by default")
    parser.add_argument("--rerank-k", type=int, default=4,
                        help="--rerank-scorer: candidates drawn per kept grasp")
    parser.add_argument("--rerank-max-depth-mm", type=float, default=None, metavar="D",
                        help="--rerank-scorer: keep candidates whose deepest hand point lies at most D mm inside the "
                             "object (the results' penetration: hand surface points against the object's first "
                             "4,096 points, nearest-point rule) ahead of every deeper one, each group in the "
                             "scorer's order; an object with too few such candidates is filled with its least deep "
                             "others. Default: no cap")
    parser.add_argument("--score-guidance", type=float, default=0.0, metavar="W",
                        help="success guidance: beside the penetration guide (wherever lambda > 0), raise the "
                             "--rerank-scorer's logit by guidance of scale W on the last --score-guidance-t-max "
                             "denoising steps (sdjax.synth.ScoreObjective); needs --rerank-scorer (with --rerank-k 1 "
                             "it only guides); 0 = off")
    parser.add_argument("--score-guidance-t-max", type=int, default=20, metavar="T",
                        help="--score-guidance: act at timesteps t <= T only (the low-noise end)")
    parser.add_argument("--score-guidance-clip", type=float, default=0.01,
                        help="--score-guidance: clip of W * grad per normalised dim and step (0.01 of the half-range: "
                             "about 1-2 mm of translation, 0.01-0.02 rad of a joint)")


def add_sample_arguments(parser) -> None:
    parser.add_argument("--objects", nargs="*", default=None,
                        help="object names, or `seen` / `unseen` for the split's training / test objects (default: "
                             "unseen); `seen` shows how well the model fits the objects it was trained on")
    parser.add_argument("--per-object", type=int, default=64, help="grasps (random object rotations) per object")
    parser.add_argument("--guidance-scale", type=float, default=0.1, help="lambda of the penetration guidance (0=off)")
    parser.add_argument("--guidance-clip", type=float, default=0.1, help="clip of lambda*grad (the original's 0.1)")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed")
    parser.add_argument("--sampler", choices=("ddpm", "ddim"), default="ddpm",
                        help="reverse process: ddpm (all T steps, the original's) or ddim (--ddim-steps steps with "
                             "noise --eta; eta 0 is deterministic)")
    parser.add_argument("--ddim-steps", type=int, default=None, help="--sampler ddim: steps (default: the model's T)")
    parser.add_argument("--eta", type=float, default=0.0,
                        help="--sampler ddim: noise of each step, 0 (deterministic) to 1 (DDPM-like)")
    add_refine_arguments(parser)
    add_rerank_arguments(parser)
    parser.add_argument("--euler-rotations", action="store_true",
                        help="draw test rotations as the original did (Euler U[0,2pi)^3) instead of uniform on SO(3)")
    parser.add_argument("--original-frame", action="store_true",
                        help="reproduce the original guidance bug (hand and object in different frames)")
    parser.add_argument("--original-back-transform", action="store_true",
                        help="reproduce the original back-transform (R, R t) instead of (R^T, R^T t)")
    parser.add_argument("--trajectory", action="store_true", help="also store every denoising state x_t")
    parser.add_argument("--no-clip-x0", action="store_true",
                        help="do not clip the predicted x0 to [-1, 1] at each step (the original never clips)")


def sampler_kwargs(args) -> dict:
    """The reverse process the sample / eval flags ask for (``--sampler``, ``--ddim-steps``, ``--eta``)."""
    method = getattr(args, "sampler", "ddpm")
    steps, eta = getattr(args, "ddim_steps", None), float(getattr(args, "eta", 0.0))
    if method == "ddpm" and (steps is not None or eta != 0.0):
        raise ValueError("--ddim-steps and --eta apply to --sampler ddim")
    if steps is not None and steps < 1:
        raise ValueError(f"--ddim-steps: expected >= 1, got {steps}")
    if not 0.0 <= eta <= 1.0:
        raise ValueError(f"--eta: expected a value in [0, 1], got {eta}")
    return {"method": method, "ddim_steps": steps, "eta": eta}


def refine_config(args):
    """The ``sdjax.synth.RefineConfig`` the --refine-* flags ask for, or None when refinement is off."""
    from sdjax.synth import RefineConfig

    steps, close = int(getattr(args, "refine_steps", 0)), int(getattr(args, "refine_close_steps", 0))
    attract = float(getattr(args, "refine_attract_mm", 10.0))
    tol = float(getattr(args, "refine_tolerance_mm", 4.0))
    if steps < 0 or close < 0:
        raise ValueError(f"--refine-steps / --refine-close-steps: expected >= 0, got {steps} / {close}")
    w_fc = float(getattr(args, "refine_fc_weight", 0.0))
    if w_fc < 0:
        raise ValueError(f"--refine-fc-weight: expected >= 0, got {w_fc}")
    w_score = float(getattr(args, "refine_score_weight", 0.0))
    if w_score < 0:
        raise ValueError(f"--refine-score-weight: expected >= 0, got {w_score}")
    if w_score > 0 and not getattr(args, "rerank_scorer", None):
        raise ValueError("--refine-score-weight needs --rerank-scorer NPZ (the scorer whose logit it raises)")
    if attract <= 0 or tol < 0:
        raise ValueError(f"--refine-attract-mm > 0 and --refine-tolerance-mm >= 0 expected, got {attract} / {tol}")
    if steps == 0 and close == 0:
        return None
    return RefineConfig(steps=steps, attract_mm=attract, pen_tolerance_mm=tol, close_steps=close, w_fc=w_fc,
                        w_score=w_score, refine_translation=not getattr(args, "refine_joints_only", False))


def refine_sampled(cfg: ExperimentConfig, grasps: dict, object_names: list[str], rcfg, timing: dict | None = None,
                   scorer=None) -> dict:
    """``grasps`` (a sampled grasps dict) with ``qpos`` refined by ``rcfg`` (``sdjax.synth.refine_grasps``, one
    jitted call for all objects); ``qpos_sampled`` keeps the samples as drawn. With ``timing`` the call runs twice
    (``_run_timed``) and ``timing`` receives ``refine_s`` (steady state) and ``compile_and_refine_s``; ``scorer``:
    the ``GraspScorer`` of ``rcfg.w_score``."""
    from sdjax.synth import refine_grasps

    sh = _synth_hand(cfg.data.hand)
    objs = _synth_objects(tuple(object_names))
    idx = jnp.asarray(object_index(object_names, grasps["object_name"]), jnp.int32)
    q = jnp.asarray(grasps["qpos"], jnp.float32)
    t: dict | None = None if timing is None else {}
    out = _run_timed(lambda: refine_grasps(sh, objs, idx, q, rcfg, scorer if rcfg.w_score > 0 else None), t)
    if timing is not None:
        timing["refine_s"], timing["compile_and_refine_s"] = t["sample_s"], t["compile_and_sample_s"]
    return {**grasps, "qpos": np.asarray(out, np.float64), "qpos_sampled": grasps["qpos"]}


def rerank_options(args):
    """(scorer, k) the --rerank-* flags ask for, or (None, 1) when reranking is off."""
    path = getattr(args, "rerank_scorer", None)
    if not path:
        return None, 1
    from sdjax.synth import load_scorer

    k = int(getattr(args, "rerank_k", 4))
    if k < 1:
        raise ValueError(f"--rerank-k: expected >= 1, got {k}")
    if not Path(path).is_file():
        raise FileNotFoundError(f"--rerank-scorer {path}: no such file (write one with `python evals/grasp_scorer.py "
                                f"--save-scorer {path}`)")
    return load_scorer(path), k


def score_guidance_options(args, scorer) -> ScoreGuidance | None:
    """The success guidance the --score-guidance flags ask for (with the --rerank-scorer ``scorer``), or None."""
    w = float(getattr(args, "score_guidance", 0.0))
    if w < 0:
        raise ValueError(f"--score-guidance: expected >= 0, got {w}")
    if w == 0:
        return None
    if scorer is None:
        raise ValueError("--score-guidance needs --rerank-scorer NPZ (the scorer whose logit it raises; --rerank-k 1 "
                         "guides without reranking)")
    t_max, clip = int(getattr(args, "score_guidance_t_max", 20)), float(getattr(args, "score_guidance_clip", 0.01))
    if t_max < 0 or clip <= 0:
        raise ValueError(f"--score-guidance-t-max >= 0 and --score-guidance-clip > 0 expected, got {t_max} / {clip}")
    return ScoreGuidance(scorer=scorer, weight=w, t_max=t_max, clip=clip)


def rerank_max_depth(args) -> float | None:
    """The --rerank-max-depth-mm cap (mm), or None."""
    d = getattr(args, "rerank_max_depth_mm", None)
    if d is not None and not d >= 0:
        raise ValueError(f"--rerank-max-depth-mm: expected >= 0 mm, got {d}")
    if d is not None and not getattr(args, "rerank_scorer", None):
        raise ValueError("--rerank-max-depth-mm needs --rerank-scorer NPZ (it orders the scorer's candidates)")
    return None if d is None else float(d)


def rerank_sampled(cfg: ExperimentConfig, grasps: dict, object_names: list[str], scorer, keep_per_object: int,
                   timing: dict | None = None, max_depth_mm: float | None = None) -> dict:
    """Each object's ``keep_per_object`` grasps of ``grasps`` with the highest ``scorer`` logit (rows kept in their
    drawn order); the kept rows carry ``rerank_logit``. ``max_depth_mm``: candidates deeper than this
    (``grasp_penetration``, the results' nearest-point rule, mm; kept rows carry it as ``rerank_depth_mm``) rank
    after every candidate within it, by ascending depth. With ``timing`` the scoring runs twice (``_run_timed``) and
    ``timing`` receives ``rerank_s`` (features and scores, steady state) and ``compile_and_rerank_s``."""
    from sdjax.synth import batch_features, feature_names

    sh = _synth_hand(cfg.data.hand)
    if scorer.feature_names and tuple(scorer.feature_names) != feature_names(sh, scorer.squeeze):
        raise ValueError("--rerank-scorer: the scorer was trained on other features than this hand's; retrain it with "
                         "evals/grasp_scorer.py")
    idx = object_index(object_names, grasps["object_name"])
    objs = _synth_objects(tuple(object_names))
    t: dict | None = None if timing is None else {}
    logit = np.asarray(_run_timed(
        lambda: scorer.logit(batch_features(sh, objs, idx, grasps["qpos"], scorer.squeeze)), t))
    depth_mm = np.zeros(len(logit))
    too_deep = np.zeros(len(logit), bool)
    if max_depth_mm is not None:
        from sdjax.robots import build_kinematics, load_hand

        depth_mm = 1000.0 * grasp_penetration(build_kinematics(load_hand(cfg.data.hand)), grasps["qpos"],
                                              grasps["object_name"], object_names)
        too_deep = depth_mm > max_depth_mm
    keep = []
    for n in object_names:
        rows = np.flatnonzero(grasps["object_name"] == n)
        # within the cap first, each group by descending logit (deeper ones by ascending depth beyond it)
        order = np.lexsort((np.where(too_deep[rows], depth_mm[rows], -logit[rows]), too_deep[rows]))
        keep.append(np.sort(rows[order[:keep_per_object]]))
    keep = np.concatenate(keep)
    if timing is not None:
        timing["rerank_s"], timing["compile_and_rerank_s"] = t["sample_s"], t["compile_and_sample_s"]
    n_rows = len(grasps["qpos"])
    out = {k: (v[keep] if isinstance(v, np.ndarray) and v.ndim and len(v) == n_rows else v) for k, v in grasps.items()}
    out["rerank_logit"] = logit[keep]
    if max_depth_mm is not None:
        out["rerank_depth_mm"] = depth_mm[keep]
    return out


def object_index(object_names, row_names) -> np.ndarray:
    """(G,) int32 position in ``object_names`` of each row's object ``row_names`` (G,)."""
    pos = {n: i for i, n in enumerate(object_names)}
    return np.asarray([pos[n] for n in row_names], np.int32)


@functools.lru_cache(maxsize=4)
def _synth_hand(hand_name: str):
    """The synthesizer's view of a hand (contact candidates, sphere proxies), built once per process."""
    from sdjax.robots import load_hand
    from sdjax.synth import build_synth_hand

    return build_synth_hand(load_hand(hand_name))


@functools.lru_cache(maxsize=4)
def _synth_objects(object_names: tuple[str, ...]):
    """The objects ``object_names`` as the synthesizer sees them, stacked (``sdjax.synth.stack_objects``), built once
    per process for every setting an evaluation refines."""
    from sdjax.data import objects
    from sdjax.synth import stack_objects, synth_object

    return stack_objects([synth_object(o) for o in objects.get_objects(list(object_names))])


def sample(cfg: ExperimentConfig, loaded, args) -> Path:
    names = eval_objects(cfg, args.objects)
    scorer, k = rerank_options(args)
    res = sample_grasps(cfg, loaded, names, args.per_object * k, guidance_scale=args.guidance_scale, seed=args.seed,
                        euler_rotations=args.euler_rotations, clip=args.guidance_clip,
                        original_frame=args.original_frame, original_back_transform=args.original_back_transform,
                        return_trajectory=args.trajectory, clip_x0=None if args.no_clip_x0 else 1.0,
                        score_guidance=score_guidance_options(args, scorer), **sampler_kwargs(args))
    rcfg = refine_config(args)
    if rcfg is not None:
        res = refine_sampled(cfg, res, names, rcfg, scorer=scorer)
    if scorer is not None:
        res = rerank_sampled(cfg, res, names, scorer, args.per_object, max_depth_mm=rerank_max_depth(args))
    out = Path(args.out or Path(args.ckpt) / "grasps.npz")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, kind="grasps", hand=cfg.data.hand, guidance_scale=args.guidance_scale, **res)
    return out


# ------------------------------------------------------------------------------------------------------------------
# evaluation
# ------------------------------------------------------------------------------------------------------------------


def add_eval_arguments(parser) -> None:
    from sdjax.sim._protocol import PRESETS as PROTOCOL_PRESETS

    add_sample_arguments(parser)
    parser.add_argument("--sim", choices=("mjx", "mujoco"), default="mjx", help="physics backend")
    parser.add_argument("--protocol", nargs="+", default=["scenediffuser"],
                        choices=tuple(PROTOCOL_PRESETS),
                        help="grasp test protocol(s); scenediffuser_rigid: PhysX-like sticking friction (MuJoCo's "
                             "noslip post-solver; in MJX sdjax.sim._mjx_noslip), 4x the steps")
    parser.add_argument("--strict-sim", choices=("mjx", "mujoco"), default=None,
                        help="backend of the strict protocol alone (default: --sim). On a GPU host, `mujoco` runs it "
                             "in a C MuJoCo process pool on the CPU cores: MJX runs strict in float64, which is the "
                             "slow part of a GPU evaluation")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes for C MuJoCo (--sim mujoco or --strict-sim mujoco; default: all cores)")
    parser.add_argument("--mjx-impl", choices=("jax", "warp"), default="jax",
                        help="--sim mjx: MJX's JAX implementation, or MuJoCo Warp (needs warp-lang)")
    parser.add_argument("--full-rollouts", action="store_true",
                        help="simulate every grasp through all six load phases; by default a grasp stops at its "
                             "first failed phase, which decides its verdict (C MuJoCo: the same verdicts; MJX: the "
                             "streaming test, sdjax.sim._mjx_stream)")
    parser.add_argument("--unpadded", action="store_true",
                        help="C MuJoCo protocols: test each object's own collision pieces, the geometry "
                             "`sdjax-synth --sim mujoco` validated the training grasps on, instead of the pieces padded "
                             "to a shared shape (MJX needs that padding to batch objects; by default C MuJoCo uses it "
                             "too, so both backends test the same geometry). The test is chaotic: 0.5 mm of padding "
                             "changes verdicts (docs/results_grasp.md, 'What limits the success rate')")
    parser.add_argument("--guidance-sweep", type=_scales, default=(0.5, 1.0), metavar="L1,L2,...",
                        help="further guidance scales evaluated beside 0 and --guidance-scale, with the same rotations "
                             "and noise, for the success-against-penetration figure (appendix Table A3's grid with "
                             "the defaults); '' = none")
    parser.add_argument("--save-grasps", default=None, metavar="NPZ",
                        help="also write every evaluated grasp with its verdict to this .npz (qpos, qpos_sampled "
                             "when refined, object_name, setting, lambda, success, penetration_mm, "
                             "penetration_sdf_mm): the labelled "
                             "samples behind the record, e.g. the training data of evals/grasp_scorer.py")


def save_evaluated_grasps(path, samples, lambdas: dict, protocol: str) -> Path:
    """Write the grasps of every setting (``samples``: (label, grasps dict, timing, (pen, pen_sdf)) as
    :func:`evaluate` holds them, each with ``success`` of ``protocol``; ``lambdas``: label -> guidance scale) to one
    .npz, rows in setting order."""
    rows = [g for _, g, _, _ in samples]
    out = {"kind": "evaluated_grasps", "protocol": protocol,
           "qpos": np.concatenate([g["qpos"] for g in rows]),
           "object_name": np.concatenate([g["object_name"] for g in rows]),
           "setting": np.concatenate([np.full(len(g["qpos"]), lab) for lab, g, _, _ in samples]),
           "lambda": np.concatenate([np.full(len(g["qpos"]), lambdas[lab], np.float32) for lab, g, _, _ in samples]),
           "success": np.concatenate([np.asarray(g["success"], bool) for g in rows]),
           "penetration_mm": np.concatenate([g["penetration_mm"] for g in rows])}
    if all("penetration_sdf_mm" in g for g in rows):
        out["penetration_sdf_mm"] = np.concatenate([g["penetration_sdf_mm"] for g in rows])
    if all("qpos_sampled" in g for g in rows):
        out["qpos_sampled"] = np.concatenate([g["qpos_sampled"] for g in rows])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)
    return path


def _scales(text: str) -> tuple[float, ...]:
    """``"0.5,1"`` -> (0.5, 1.0): the --guidance-sweep values (non-negative)."""
    import argparse

    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers such as 0.5,1.0, got {text!r}") from None
    if any(v < 0 for v in vals):
        raise argparse.ArgumentTypeError(f"guidance scales must be >= 0, got {text!r}")
    return vals


def sweep_labels(guidance_scale: float, sweep=()) -> list[tuple[str, float]]:
    """The (label, lambda) settings one evaluation runs, lambda ascending: ``without_guidance`` (0),
    ``with_guidance`` (``guidance_scale``, both kept when it is 0) and ``lambda_<v>`` for each further sweep value
    not already among them."""
    rows = [("without_guidance", 0.0), ("with_guidance", float(guidance_scale))]
    for v in dict.fromkeys(float(v) for v in sweep):
        if v not in (lam for _, lam in rows):
            rows.append((f"lambda_{v:g}", v))
    return sorted(rows, key=lambda r: r[1])  # stable: without_guidance stays first when --guidance-scale is 0


def physics_test(hand, names, qpos, object_name, protocol, backend, workers=None, timings: dict | None = None,
                 log=None, early_exit: bool = False, padded: bool = True):
    """Run the grasp test on every grasp at once (``sdjax.sim.evaluate_grasps_multi``: hulls padded to a shared
    structure, so the MJX backend runs one batch per piece bucket and compiles once per bucket, the C backend the same
    padded scenes); returns (success (G,), seconds). ``timings`` (MJX) receives ``compile_s`` and ``run_s``;
    ``log`` gets ``evaluate_grasps_multi``'s stage lines (buckets, compile, each bucket's run); ``early_exit``: each
    grasp stops at its first failed load phase (its verdict is then decided); ``padded=False`` (C MuJoCo): the
    objects' own collision pieces instead of the shared padding."""
    from sdjax.data import objects
    from sdjax.sim import evaluate_grasps_multi

    names = list(names)
    idx = object_index(names, object_name)
    kw = {"timings": timings} if backend == "mjx" and timings is not None else {}
    t0 = time.perf_counter()
    v = evaluate_grasps_multi(hand, objects.get_objects(names), qpos, idx, protocol=protocol,
                              backend=backend, workers=workers, log=log, early_exit=early_exit, padded=padded,
                              **kw)
    if timings is not None:
        timings["verdicts"] = v
    return v.success, time.perf_counter() - t0


@jax.jit
def _surface_points(kin, q33):
    """(G, P, 3) hand surface points (m) of MultiDex qpos rows ``q33`` (G, 33); one program per batch size."""
    from sdjax.robots import hand_points, qpos33_to_pose

    def one(q):
        t, R, q24 = qpos33_to_pose(q)
        return hand_points(kin, t, R, q24)[0]

    return jax.vmap(one)(q33)


def _per_object_depths(kin, qpos: np.ndarray, object_name: np.ndarray, names, *depth_of) -> tuple[np.ndarray, ...]:
    """One (G,) array per function of ``depth_of``: ``f(hand points (g, P, 3), object name)`` for each object's
    rows; the hand FK of every row runs once, in one call, whatever the number of functions."""
    out = tuple(np.zeros(len(qpos)) for _ in depth_of)
    if not len(qpos):
        return out
    hp = np.asarray(_surface_points(kin, jnp.asarray(qpos, jnp.float32)))
    for n in names:
        sel = np.nonzero(object_name == n)[0]
        if len(sel):
            for pen, f in zip(out, depth_of):
                pen[sel] = f(hp[sel], n)
    return out


def _nearest_point_depth(hp: np.ndarray, name: str) -> np.ndarray:
    """(g,) max nearest-point depth (m) of hand points ``hp`` (g, P, 3) in object ``name``."""
    from sdjax.data import objects
    from sdjax.tasks.grasp_metrics import penetration_depth

    pts, nrm = objects.get_surface(name)  # no SDF grid needed (a cold host need not rebuild it)
    return penetration_depth(hp, pts[:4096], nrm[:4096])


def _sdf_depth(hp: np.ndarray, name: str) -> np.ndarray:
    """(g,) max SDF depth (m) of hand points ``hp`` (g, P, 3) in object ``name``."""
    from sdjax.data import objects
    from sdjax.tasks.grasp_metrics import sdf_penetration_depth

    return sdf_penetration_depth(hp, objects.get_object(name).sdf)


def grasp_penetration(kin, qpos: np.ndarray, object_name: np.ndarray, names) -> np.ndarray:
    """(G,) per-grasp max signed depth of hand surface points inside the object (m), nearest-point rule."""
    return _per_object_depths(kin, qpos, object_name, names, _nearest_point_depth)[0]


def grasp_penetration_sdf(kin, qpos: np.ndarray, object_name: np.ndarray, names) -> np.ndarray:
    """(G,) per-grasp max depth of hand surface points inside the object by its SDF (m; ``sdf_penetration_depth``):
    the same quantity as :func:`grasp_penetration` without the nearest-point rule's false depths at edges."""
    return _per_object_depths(kin, qpos, object_name, names, _sdf_depth)[0]


def grasp_penetrations(kin, qpos: np.ndarray, object_name: np.ndarray, names) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`grasp_penetration`, :func:`grasp_penetration_sdf`) of the same rows, from one hand FK."""
    return _per_object_depths(kin, qpos, object_name, names, _nearest_point_depth, _sdf_depth)


def summarize(kin, qpos, object_name, success, names, mu, sd, pen=None, pen_sdf=None) -> dict:
    """The results-file metrics (fractions, rad, mm) from per-grasp verdicts (``pen`` / ``pen_sdf``: precomputed
    :func:`grasp_penetration` / :func:`grasp_penetration_sdf`, m)."""
    from sdjax.tasks.grasp_metrics import grasp_metrics

    if pen is None and pen_sdf is None:
        pen, pen_sdf = grasp_penetrations(kin, qpos, object_name, names)
    pen = grasp_penetration(kin, qpos, object_name, names) if pen is None else pen
    pen_sdf = grasp_penetration_sdf(kin, qpos, object_name, names) if pen_sdf is None else pen_sdf
    m = grasp_metrics(qpos[:, 9:33], success, object_name, penetration=pen, mu=mu, sigma=sd, penetration_sdf=pen_sdf)
    ks = m.get("ksigma", {})

    def kval(k):
        v = ks.get(k, ks.get(str(k), {}))
        return float(v.get("rate", float("nan"))) if isinstance(v, dict) else float(v)

    return {"success_1sigma": kval(1), "success_2sigma": kval(2), "success_3sigma": kval(3),
            "success_all": float(m["success_rate"]), "diversity_rad": float(m["diversity_rad"]),
            "penetration_mm": float(m["penetration_mm"]), "penetration_sdf_mm": float(m["penetration_sdf_mm"]),
            "grasps": int(m["n"]),
            "ksigma_subset_sizes": {str(k): (v.get("n") if isinstance(v, dict) else None) for k, v in ks.items()},
            "mean_penetration_all_mm": float(1000 * pen.mean()),
            "mean_penetration_sdf_all_mm": float(1000 * np.mean(pen_sdf)), "per_object": m["per_object"]}


def training_summary(cfg: ExperimentConfig) -> dict:
    """What the evaluated checkpoint was trained with (network, data, schedule), for the results record."""
    m, t = cfg.model, cfg.train
    return {"encoder": m.encoder, "attention": m.attention, "d_model": m.d_model, "nblocks": m.nblocks,
            "n_points": m.n_points, "T": cfg.diffusion.steps, "batch_size": t.batch_size, "lr": t.lr,
            "max_steps": t.steps, "time_limit_s": t.time_limit_s,
            "dataset": cfg.data.data_dir or str(resolve_dataset(cfg.data.dataset)),
            "max_penetration_mm": cfg.data.max_penetration_mm,
            **({"penetration_rule": cfg.data.penetration_rule} if cfg.data.max_penetration_mm > 0 else {}),
            **({"min_robustness": cfg.data.min_robustness, "robustness": str(robustness_path(cfg.data))}
               if cfg.data.min_robustness > 0 else {})}


def evaluate(cfg: ExperimentConfig, loaded, args) -> dict:
    from sdjax.robots import build_kinematics, load_hand
    from sdjax.sim import failure_phases, get_protocol, phase_counts

    names = eval_objects(cfg, args.objects)
    hand = load_hand(cfg.data.hand)
    kin = build_kinematics(hand)
    mu = np.asarray(loaded.meta.get("joint_mean", np.zeros(24)))
    sd = np.asarray(loaded.meta.get("joint_std", np.ones(24)))
    mjx_impl = getattr(args, "mjx_impl", "jax")
    sim_of = {p: (getattr(args, "strict_sim", None) or args.sim) if p == "strict" else args.sim for p in args.protocol}
    if mjx_impl == "warp":  # the MuJoCo Warp route has no noslip: such protocols run in C MuJoCo
        sim_of.update({p: "mujoco" for p in args.protocol if get_protocol(p).noslip_iterations > 0})
    rcfg = refine_config(args)
    scorer, rerank_k = rerank_options(args)
    max_depth = rerank_max_depth(args)
    sg = score_guidance_options(args, scorer)
    draw = args.per_object * rerank_k  # candidates drawn per object (rerank: the best per_object are kept)
    on_partial = getattr(args, "on_partial", None)  # the CLI's writer of the record so far (a cut-off run keeps it)
    padded = not getattr(args, "unpadded", False)
    if not padded and "mjx" in sim_of.values():
        raise ValueError("--unpadded needs C MuJoCo for every protocol (--sim mujoco, and --strict-sim mujoco if "
                         "given): MJX batches objects through their shared padding")
    t_start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"sdjax-eval [{time.perf_counter() - t_start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    out: dict = {"guidance_scale": args.guidance_scale, "objects": list(names), "per_object": args.per_object,
                 "backend": args.sim, "mjx_impl": mjx_impl if args.sim == "mjx" else None,
                 "backend_by_protocol": sim_of,
                 "early_exit": not getattr(args, "full_rollouts", False), "padded_hulls": padded,
                 "sampler": sampler_kwargs(args),
                 "refine": None if rcfg is None else dataclasses.asdict(rcfg),
                 "rerank": None if scorer is None else {"scorer": str(args.rerank_scorer), "k": rerank_k,
                                                        **({} if max_depth is None else {"max_depth_mm": max_depth})},
                 "score_guidance": None if sg is None else {"scorer": str(args.rerank_scorer), "weight": sg.weight,
                                                            "t_max": sg.t_max, "clip": sg.clip},
                 "training": {**training_summary(cfg), "command": getattr(loaded, "command", "")},
                 "timing": {}}
    settings = sweep_labels(args.guidance_scale, getattr(args, "guidance_sweep", ()))
    out["sweep"] = [{"label": label, "lambda": lam} for label, lam in settings]
    samples = []
    kw = dict(seed=args.seed, euler_rotations=args.euler_rotations, clip=args.guidance_clip,
              original_frame=args.original_frame, original_back_transform=args.original_back_transform,
              clip_x0=None if args.no_clip_x0 else 1.0, score_guidance=sg, **sampler_kwargs(args))
    # the two main rows each in a call of their own (their timings are the 640-grasp figures); the further lambdas
    # of the sweep together in one vmapped program (one compile for all of them)
    main = [(lab, lam) for lab, lam in settings if lab in ("without_guidance", "with_guidance") or lam <= 0]
    rest = [(lab, lam) for lab, lam in settings if (lab, lam) not in main]
    drawn: dict = {}
    for label, lam in main:
        timing: dict = {}
        drawn[label] = (sample_grasps(cfg, loaded, names, draw, guidance_scale=lam, timing=timing, **kw),
                        timing)
        log(f"sampled {len(drawn[label][0]['qpos'])} grasps, lambda {lam:g}: {timing['compile_and_sample_s']:.1f} s "
            f"with the compile, {timing['sample_s']:.2f} s without")
    if rest:
        timing = {}
        many = sample_grasps_sweep(cfg, loaded, names, draw, [lam for _, lam in rest], timing=timing, **kw)
        for (label, _), g in zip(rest, many):
            drawn[label] = (g, {**timing, "scales_in_call": len(rest)})
        log(f"sampled {len(rest)} x {len(many[0]['qpos'])} grasps, lambdas {', '.join(f'{v:g}' for _, v in rest)} "
            f"in one call: {timing['compile_and_sample_s']:.1f} s with the compile, {timing['sample_s']:.2f} s without")
    for label, lam in settings:
        g, timing = drawn[label]
        if rcfg is not None:
            g = refine_sampled(cfg, g, names, rcfg, timing, scorer=scorer)
            log(f"refined {len(g['qpos'])} grasps, lambda {lam:g}: {timing['refine_s']:.2f} s")
        if scorer is not None:
            g = rerank_sampled(cfg, g, names, scorer, args.per_object, timing, max_depth_mm=max_depth)
            log(f"kept the best {len(g['qpos'])} of {draw * len(names)} by the scorer, lambda {lam:g}: "
                f"{timing['rerank_s']:.2f} s")
        pen, pen_sdf = grasp_penetrations(kin, g["qpos"], g["object_name"], names)
        g["penetration_mm"] = 1000.0 * np.maximum(pen, 0.0)  # depth inside the object; 0 when not touching
        g["penetration_sdf_mm"] = 1000.0 * np.maximum(pen_sdf, 0.0)
        samples.append((label, g, timing, (pen, pen_sdf)))
    # every setting's grasps in one physics call per protocol: on MJX one batch per piece bucket, so each bucket
    # compiles once and runs full batches instead of one small batch per setting
    q_all = np.concatenate([g["qpos"] for _, g, _, _ in samples])
    name_all = np.concatenate([g["object_name"] for _, g, _, _ in samples])
    for proto in args.protocol:
        st: dict = {}
        pr = dataclasses.replace(get_protocol(proto), mjx_impl=mjx_impl)
        log(f"physics test, protocol {proto}, {sim_of[proto]}: {len(q_all)} grasps ...")
        success_all, sim_s = physics_test(hand, names, q_all, name_all, pr, sim_of[proto], args.workers, timings=st,
                                         log=lambda line: log("  " + line), early_exit=out["early_exit"],
                                         padded=padded)
        log(f"  done in {sim_s:.1f} s" + (f" ({st['compile_s']:.1f} s compiling, {st['run_s']:.1f} s running)"
                                          if "compile_s" in st else ""))
        v = st.pop("verdicts", None)  # None from a physics function that does not report them
        phases = None if v is None else failure_phases(v, pr.max_displacement, pr.max_init_penetration)
        i = 0
        for label, g, timing, (pen, pen_sdf) in samples:
            k = len(g["qpos"])
            success = success_all[i:i + k]
            i += k
            g.setdefault("success", success)  # verdicts of the first protocol, for figures and the viewer
            out.setdefault(proto, {})[label] = summarize(kin, g["qpos"], g["object_name"], success, names, mu, sd,
                                                         pen=pen, pen_sdf=pen_sdf)
            if phases is not None:  # where each failing grasp let go (sdjax.sim.failure_phases)
                out[proto][label]["failure_phases"] = phase_counts(phases[i - k:i])
            out["timing"][f"{label}_{proto}"] = {
                "sample_s": timing["sample_s"], "grasps": int(k), "padded_hulls": padded,
                **({"refine_s": timing["refine_s"]} if "refine_s" in timing else {}),
                **({"rerank_s": timing["rerank_s"], "drawn": int(draw * len(names))} if "rerank_s" in timing
                   else {}),
                # > 1: sample_s is that of one call drawing the grasps of this many lambdas
                **({"scales_in_call": timing["scales_in_call"]} if "scales_in_call" in timing else {}),
                # the physics call holds every setting's grasps (grasps_in_batch); MJX: run time of the compiled
                # programs, compilation apart
                "grasps_in_batch": int(len(q_all)), "simulate_s": st.get("run_s", sim_s), "simulate_wall_s": sim_s,
                "backend": sim_of[proto], **({"compile_s": st["compile_s"]} if "compile_s" in st else {})}
        if on_partial is not None and proto != args.protocol[-1]:
            on_partial(out)
    if getattr(args, "save_grasps", None):
        log(f"wrote {save_evaluated_grasps(args.save_grasps, samples, dict(settings), args.protocol[0])}")
    for label, g, _, _ in samples:
        if label in ("without_guidance", "with_guidance"):  # the grasp-grid figures show these two
            out.setdefault("_grasps", {})[label] = g
    return out


def print_table(rec: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    for proto in ("scenediffuser", "strict"):
        if proto not in rec:
            continue
        t = Table(title=f"grasp_multidex, protocol {proto}, {len(rec['objects'])} objects x {rec['per_object']} "
                        f"(lambda = {rec['guidance_scale']}, {rec['backend']})")
        for c in ("guidance", "succ 1sig %", "2sig %", "3sig %", "all %", "div (rad)", "pen (mm)", "pen SDF (mm)",
                  "grasps"):
            t.add_column(c, justify="right")
        for label in ("without_guidance", "with_guidance"):
            m = rec[proto][label]
            t.add_row(label.split("_")[0], *(f"{100 * m[k]:.2f}" for k in ("success_1sigma", "success_2sigma",
                                                                            "success_3sigma", "success_all")),
                      f"{m['diversity_rad']:.4f}", f"{m['penetration_mm']:.2f}",
                      f"{m.get('penetration_sdf_mm', float('nan')):.2f}", str(m["grasps"]))
        Console().print(t)
        for label in ("without_guidance", "with_guidance"):
            fp = rec[proto][label].get("failure_phases")
            if fp:
                lost = ", ".join(f"{k} {v}" for k, v in fp.items() if k != "pass" and v)
                print(f"  {label.replace('_', ' ')}: {fp['pass']} passed; failures by phase: {lost or 'none'}")


def figures(cfg: ExperimentConfig, res: dict, out_dir, *, n: int = 8, max_faces: int = 2500) -> list[Path]:
    """``grasps_<setting>.png``: a grid of sampled grasps on the unseen objects (one per object first), green where
    the physics test passed, red where it failed, with the penetration depth; one figure per sampling setting (with
    and without guidance). ``guidance_sweep.png``: success against penetration over every evaluated lambda."""
    import matplotlib.pyplot as plt

    from sdjax.viz import figures as F

    paths = []
    for label, g in res.get("_grasps", {}).items():
        r = {"kind": np.array("grasps"), "hand": np.array(cfg.data.hand),
             **{k: g[k] for k in ("qpos", "object_name", "success", "penetration_mm") if k in g}}
        path = Path(out_dir) / f"grasps_{label}.png"
        fig = F.grasp_grid(r, path, n=n, max_faces=max_faces, title=f"grasp_multidex, {label.replace('_', ' ')}: "
                           "green = passes the physics test")
        plt.close(fig)
        paths.append(path)
    if any(p in res for p in ("scenediffuser", "strict")):
        path = Path(out_dir) / "guidance_sweep.png"
        plt.close(F.guidance_sweep(res, path, title="grasp_multidex: success against penetration across lambda"))
        paths.append(path)
    return paths
