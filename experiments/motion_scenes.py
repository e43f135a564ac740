"""motion_scenes: scene-conditioned human motion generation (SceneDiffuser section 7, motion).

Body: the built-in MuJoCo body in procedural rooms by default; SMPL-X in the PROX scenes with the LEMO fits when
``--smplx-dir DIR --prox-dir DIR`` are given (the route of ``experiments/_human.py``): items are ``model.horizon``
(60) consecutive LEMO frames of one sequence (79-D each) whose start and end are ``data.min_travel`` (0.2 m) apart,
every ``data.window_stride`` frames.

Data: procedural furnished rooms with 60-frame built-in-body motions (walk, sit down, stand up, stand and turn)
made by the optimisation generator of ``sdjax.data.human_motion`` and cached by
``sdjax.tasks.human.motion.build_motion_dataset`` (train rooms + unseen test rooms, seeded).
Model: x = min-max normalised (60, 27) motion, T = 200, position embedding, L2, PointTransformer over 32768
xyz+rgb room points; ``--data.observation true`` gives the model the start frame (inpainting), as the original's
"w/ start" checkpoint.
Guidance: SceneDiffuser's motion optimizer -- collision A6 (alpha 1.0) + contact A7 (alpha 0.02, true distances,
downward-normal mask), both over frames 1.., + smoothness A8 (alpha 0.001), clip 0.1 before scaling by lambda 2.5
(the paper's; the original script used 1.0), div_var.
Evaluation: K = 20 samples per case (a case = a test room and, with observation, a start frame taken from one of
the room's generated motions), with and without guidance, same key: APD/std of translation, parameters and
markers, non-collision, contact at 0.02 m, per frame. ``--results`` writes docs/results/motion_scenes.json and
re-renders docs/results_human.md (pose and motion sections).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from experiments import _human as H
from sdjax.config import DiffusionConfig, ExperimentConfig, ModelConfig, TrainConfig

CLI_ALIASES = H.CLI_ALIASES
finalize_config = H.finalize_config


@dataclasses.dataclass(frozen=True)
class MotionData(H.ProxRoute):
    """Data settings.

    Attributes:
      cache_dir: dataset cache root (empty = $SDJAX_CACHE/motion_scenes or ~/.cache/sdjax/motion_scenes).
      n_rooms, n_test, seed, scene_points, max_splits, candidates, steps, lr, n_walks, n_stands: the dataset
        (:class:`sdjax.tasks.human.motion.MotionDataConfig`).
      use_color: rgb/255 as point features (c_in = 6). rotate: random z-rotation of training items.
      observation: condition on the first frame (inpainting) in training and sampling.
      sdf_dim: nodes per axis of each room's SDF grid (guidance and the vertex-side non-collision score).
      guide_points: room points used by the contact guidance (a fixed random subset).
      smplx_dir, prox_dir, lemo_dir, gender, train_scenes, test_scenes, frame_interval: the SMPL-X / PROX route
        (:class:`experiments._human.ProxRoute`; both folders or neither).
      min_travel: a PROX window's first and last translations are at least this far apart, m.
      window_stride: frames between the starts of consecutive PROX training windows.
      test_refs: LEMO windows per test scene: the start frames of the cases (with observation) and the
        reference row.
    """

    cache_dir: str = ""
    n_rooms: int = 24
    n_test: int = 4
    seed: int = 2023
    scene_points: int = 65536
    max_splits: int = 2
    candidates: int = 3
    steps: int = 100
    lr: float = 0.01
    n_walks: int = 4
    n_stands: int = 2
    use_color: bool = True
    rotate: bool = True
    observation: bool = False
    sdf_dim: int = 128
    guide_points: int = 4096
    min_travel: float = 0.2
    window_stride: int = 1
    test_refs: int = 8


CONFIG = ExperimentConfig(
    name="motion_scenes",
    task="motion",
    diffusion=DiffusionConfig(steps=200, schedule="linear", beta_start=1e-4, beta_end=1e-2, loss="l2",
                              t_sampling="half"),
    model=ModelConfig(d_x=27, horizon=60, encoder="pointtransformer", attention="cross", use_position_embedding=True,
                      c_in=6, n_points=32768, d_model=512, nblocks=4),
    train=TrainConfig(steps=30000, batch_size=128, lr=1e-4, log_every=100, ckpt_every=2000),
    data=MotionData(),
)

PRESETS = {
    # small CPU run: 5 rooms (4 train, 1 unseen test), 2 refined copies per reference, 2048 model points, a narrow
    # net (d_model 256: GroupNorm(32) in the eps-net needs several channels per group), lr 1e-3
    "cpu": {"data.n_rooms": 5, "data.n_test": 1, "data.max_splits": 1, "data.candidates": 2, "data.steps": 60,
            "data.lr": 0.015, "data.sdf_dim": 128, "data.guide_points": 1024,
            "model.n_points": 2048, "model.d_model": 256, "model.nblocks": 1, "model.num_heads": 4,
            "model.dim_head": 64, "model.encoder_width": 0.25, "train.batch_size": 16, "train.lr": 1e-3,
            "train.steps": 1500, "train.time_limit_s": 480, "train.log_every": 25, "train.ckpt_every": 250},
}


def data_config(cfg: ExperimentConfig):
    from sdjax.tasks.human.motion import MotionDataConfig

    d = cfg.data
    return MotionDataConfig(n_rooms=d.n_rooms, n_test=d.n_test, seed=d.seed, scene_points=d.scene_points,
                            max_splits=d.max_splits, frames=cfg.model.horizon, candidates=d.candidates,
                            steps=d.steps, lr=d.lr, n_walks=d.n_walks, n_stands=d.n_stands)


def data_dir(cfg: ExperimentConfig):
    from sdjax.tasks.human.motion import build_motion_dataset

    return build_motion_dataset(data_config(cfg), cfg.data.cache_dir or None, verbose=True)


def train_data(cfg: ExperimentConfig):
    if H.uses_smplx(cfg):
        return H.prox_train_data(cfg, horizon=cfg.model.horizon, stride=cfg.data.window_stride,
                                 min_travel=cfg.data.min_travel, observation=cfg.data.observation)
    from sdjax.tasks.human.motion import MotionTrainData, load_motion_split

    rooms = load_motion_split(data_dir(cfg), "train")
    return MotionTrainData(rooms, n_points=cfg.model.n_points, rotate=cfg.data.rotate, use_color=cfg.data.use_color,
                           observation=cfg.data.observation)


def add_eval_arguments(parser) -> None:
    parser.add_argument("--samples", type=int, default=20, help="samples per case (K)")
    parser.add_argument("--cases-per-room", type=int, default=1,
                        help="cases per test room (with observation each case has its own start frame)")
    parser.add_argument("--scale", type=float, default=2.5, help="guidance lambda (the paper's 2.5)")
    parser.add_argument("--collision-weight", type=float, default=1.0, help="alpha_1 (A6)")
    parser.add_argument("--contact-weight", type=float, default=0.02, help="alpha_2 (A7)")
    parser.add_argument("--smoothness-weight", type=float, default=0.001, help="alpha_3 (A8)")
    H.add_guide_step_arguments(parser)
    parser.add_argument("--guide-points", type=int, default=0,
                        help="room points of the contact guidance (0 = the checkpoint's data.guide_points)")
    parser.add_argument("--max-rooms", type=int, default=0, help="evaluate the first N test rooms (0 = all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--results", action="store_true",
                        help="write docs/results/motion_scenes.json and re-render docs/results_human.md")


def evaluate(cfg: ExperimentConfig, loaded, args, rooms=None) -> dict:
    """Sample K motions per case with and without guidance (the same keys) and score them.

    Returns a dict with ``with_guidance`` / ``without_guidance`` (case means of :func:`motion_metrics`),
    ``test_data`` (the generator's own motions of the test rooms, one case per room), ``per_case`` and settings.
    """
    import jax
    from scipy.spatial import cKDTree

    from sdjax.tasks.human import HumanGuidanceWeights
    from sdjax.tasks.human import motion as M
    from sdjax.tasks.human import pose as P
    from sdjax.tasks.human.body import body_name

    d = cfg.data
    H.check_smplx_route(cfg)
    if rooms is None:
        rooms = (H.prox_scenes(cfg, "test", horizon=cfg.model.horizon, min_travel=d.min_travel, n_refs=d.test_refs)
                 if H.uses_smplx(cfg) else M.load_motion_split(data_dir(cfg), "test"))
    n_max = getattr(args, "max_rooms", 0)
    rooms = rooms[:n_max] if n_max else rooms
    K = int(getattr(args, "samples", 20))
    n_cases = max(1, int(getattr(args, "cases_per_room", 1)))
    seed = int(getattr(args, "seed", 0))
    xmin, xmax = H.checkpoint_bounds(loaded)
    w = HumanGuidanceWeights(collision=float(getattr(args, "collision_weight", 1.0)),
                             contact=float(getattr(args, "contact_weight", 0.02)),
                             smoothness=float(getattr(args, "smoothness_weight", 0.001)))
    scale = float(getattr(args, "scale", 2.5))
    body = H.route_body(cfg)
    T = cfg.model.horizon
    sampler = M.make_motion_sampler(loaded.module(), loaded.schedule, body, xmin, xmax, frames=T, scale=scale,
                                    weights=w, **H.guide_step_settings(args))
    markers = P.marker_indices(body)
    per_case: list[dict] = []
    data_rows: list[dict] = []
    timing = {"with_guidance": 0.0, "without_guidance": 0.0}
    for ri, room in enumerate(rooms):
        rng = np.random.default_rng([seed, ri])
        feats = room.features(d.use_color)
        pts = feats[rng.choice(len(feats), cfg.model.n_points, replace=False)][None]
        n_guide = int(getattr(args, "guide_points", 0)) or d.guide_points
        gpts = room.points[rng.choice(len(room.points), min(n_guide, len(room.points)), replace=False)]
        sdf = H.eval_sdf(cfg, room)
        tree = cKDTree(np.asarray(room.points, np.float64))
        if room.poses is not None and len(room.poses) >= 2:  # the test data of this unseen room, a reference row
            data_rows.append(M.motion_metrics(body, room.poses, sdf, room.points, markers, w, tree=tree))
        n_have = 0 if room.poses is None else len(room.poses)
        picks = rng.choice(n_have, min(n_cases, n_have), replace=False) if n_have else [None]
        for ci, pick in enumerate(picks):
            start = None
            rec = {"room": room.name, "case": ci}
            if d.observation:
                if pick is None:
                    raise ValueError(f"room {room.name}: no motions to take a start frame from")
                start = P.normalize(room.poses[pick][0], xmin, xmax)
                rec["start_kind"] = str(room.kind[pick])
            for name, guided in (("without_guidance", False), ("with_guidance", True)):
                key = jax.random.fold_in(jax.random.PRNGKey(seed), ri * 1009 + ci)  # same key in both settings
                t0 = time.perf_counter()
                x = np.asarray(jax.block_until_ready(sampler(pts, sdf, gpts, key, K, guided, start)))
                timing[name] += time.perf_counter() - t0
                mot = P.denormalize(x, xmin, xmax)
                rec[name] = M.motion_metrics(body, mot, sdf, room.points, markers, w, tree=tree)
                rec.setdefault("_motions", {})[name] = mot
            per_case.append(rec)
            print(f"motion_scenes eval: {room.name} case {ci}: non_collision "
                  f"{rec['without_guidance']['non_collision']:.4f} -> {rec['with_guidance']['non_collision']:.4f}, "
                  f"contact {rec['without_guidance']['contact']:.3f} -> {rec['with_guidance']['contact']:.3f}",
                  flush=True)
    out: dict = {"body": body_name(body), "rooms": len(rooms), "cases": len(per_case), "samples_per_case": K,
                 "frames": T, "observation": bool(d.observation), "scale": scale,
                 **H.guide_step_record(args), "alpha_collision": w.collision,
                 "alpha_contact": w.contact, "alpha_smoothness": w.smoothness, "contact_threshold_m": 0.02,
                 "contact_distance": "true", "markers": int(len(markers)), "model_points": cfg.model.n_points,
                 "guide_points": int(getattr(args, "guide_points", 0)) or d.guide_points,
                 "train_step": int(getattr(loaded, "step", 0))}
    out.update(H.aggregate_settings(per_case, timing, body_name(body)))
    if data_rows:
        out["test_data"] = H.mean_rows(data_rows)
        out["test_data"]["motions"] = int(sum(len(r.poses) for r in rooms if r.poses is not None))
    out["per_case"] = [{k: v for k, v in r.items() if not k.startswith("_")} for r in per_case]
    out["_motions"] = [r["_motions"] for r in per_case]
    if getattr(args, "results", False):
        write_results(out, cfg)
    return out


TABLE_KEYS = ("apd_transl", "std_transl", "apd_params", "std_params", "apd_markers", "std_markers",
              "non_collision", "non_collision_sdf", "contact", "objective_collision", "objective_contact",
              "objective_smoothness")


def write_results(out: dict, cfg: ExperimentConfig, path=None, md_path=None) -> dict:
    """Write docs/results/motion_scenes.json (stamped with command, date, machine) and re-render
    docs/results_human.md from it and docs/results/pose_scenes.json."""
    from pathlib import Path

    from sdjax import results

    rec = results.stamp({k: v for k, v in out.items() if not k.startswith("_")})
    rec["config"] = {"model.n_points": cfg.model.n_points, "model.d_model": cfg.model.d_model,
                     "model.nblocks": cfg.model.nblocks, "model.encoder_width": cfg.model.encoder_width,
                     "data.n_rooms": cfg.data.n_rooms, "data.n_test": cfg.data.n_test,
                     "data.observation": cfg.data.observation, "train.steps": cfg.train.steps,
                     "train.time_limit_s": cfg.train.time_limit_s, "train.batch_size": cfg.train.batch_size}
    if H.uses_smplx(cfg):
        rec["config"].update({"data.gender": cfg.data.gender, "data.train_scenes": list(cfg.data.train_scenes),
                              "data.test_scenes": list(cfg.data.test_scenes), "data.min_travel": cfg.data.min_travel})
        del rec["config"]["data.n_rooms"], rec["config"]["data.n_test"]
    path = Path(path) if path else results.RESULTS_DIR / "motion_scenes.json"
    results.write_json(path, rec)
    import experiments.pose_scenes as pose_exp

    pose_exp.render_human_md(md_path, motion_rec=rec)
    return rec


def render_section(rec: dict) -> str:
    """The motion section of docs/results_human.md from a motion_scenes.json record (never typed by hand)."""
    lines = ["# Human motion in scenes: results", "",
             "Generated from `docs/results/motion_scenes.json` by `experiments/motion_scenes.py` (`render_section`); "
             "do not edit by hand.", "",
             f"Command: `{rec.get('command')}`  ", f"Machine: {rec.get('machine')}, date {rec.get('date')}, "
             f"checkpoint step {rec.get('train_step')}.", "",
             f"Body: **{rec.get('body')}**, {rec.get('frames')}-frame motions "
             f"({'79-D SMPL-X' if rec.get('body') == 'smplx' else '27-D'} poses), "
             f"{'with' if rec.get('observation') else 'without'} the start frame given. {rec.get('cases')} case(s) "
             f"in {rec.get('rooms')} unseen "
             f"{'PROX test scene' if rec.get('body') == 'smplx' else 'procedural test room'}(s) x "
             f"{rec.get('samples_per_case')} samples, "
             f"guidance lambda {rec.get('scale')} (alpha collision {rec.get('alpha_collision')}, contact "
             f"{rec.get('alpha_contact')}, smoothness {rec.get('alpha_smoothness')}), contact threshold "
             f"{rec.get('contact_threshold_m')} m by true distance, {rec.get('markers')} marker vertices, "
             f"{rec.get('model_points')} model points, {rec.get('guide_points')} room points in the contact "
             "guidance.", "",
             "| metric | without guidance | with guidance | test-room data motions (generator) |", "|---|---|---|---|"]
    lines += H.metric_rows(rec, TABLE_KEYS)
    lines += ["", "Definitions: as for poses, per frame: APD over the K samples at each frame, averaged over the "
              "frames, and std over the samples of the (K, frames, .) tensor, for translation (m), the other 24 parameters "
              "(rad) and the marker vertices at zero translation (m); non_collision (scene points outside the body), "
              "non_collision_sdf (body vertices outside the scene) and contact (a contact-part vertex within "
              "0.02 m) are per-frame scores averaged over frames, samples and cases; objective_collision / "
              "objective_contact are A6 / A7 over frames 1.. and objective_smoothness is A8 (mean squared second "
              "difference of the vertices, m^2). The last column scores the generator's own (optimised, checked) "
              "motions of the same unseen rooms as one case per room (its diversity is across different motions).",
              ""]
    if rec.get("machine") == "cpu":
        lines += ["Status: a smoke-scale CPU run (the settings below: a few rooms, a narrow net, minutes of "
                  "training), so the unguided samples are far from the data distribution; the full configuration "
                  "runs on a GPU with `bash evals/device/motion_h100.sh`.", ""]
    cfg = rec.get("config", {})
    if cfg:
        lines += ["Run settings: " + ", ".join(f"`{k}={v}`" for k, v in cfg.items()) + ".", ""]
    lines += ["## Per case", "", "| room | case | setting | non_collision | non_collision_sdf | contact | apd_transl | "
              "apd_markers | objective_smoothness |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rec.get("per_case", []):
        for name in ("without_guidance", "with_guidance"):
            m = r[name]
            lines.append(f"| {r['room']} | {r['case']} | {name} | {m['non_collision']:.4f} | "
                         f"{m['non_collision_sdf']:.4f} | {m['contact']:.3f} | {m['apd_transl']:.3f} | "
                         f"{m['apd_markers']:.3f} | {m['objective_smoothness']:.3g} |")
    lines += ["", "## Reference (not like-for-like)", "",
              "SceneDiffuser reports motion generation on PROX/LEMO with SMPL-X (20 samples per case, with and "
              "without the start frame), with its contact score on squared distances (effectively 0.141 m, "
              "reference 7.4) and a different body and scene set, so its numbers are a reference only. The "
              "project's reference material does not contain the main-paper motion table, so no value is "
              "reproduced here rather than typed from memory.", ""]
    return "\n".join(lines)


def print_table(rec: dict) -> None:
    print(f"motion_scenes ({rec.get('body')}): {rec.get('cases')} case(s) x {rec.get('samples_per_case')} samples")
    H.print_metrics(rec, TABLE_KEYS)
