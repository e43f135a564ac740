"""pose_scenes: scene-conditioned human pose generation (SceneDiffuser section 7, pose).

Body: the built-in MuJoCo body in procedural rooms by default; SMPL-X in the PROX scenes with the LEMO fits when
``--smplx-dir DIR --prox-dir DIR`` are given (``data.smplx_dir`` / ``data.prox_dir``; the route of
``experiments/_human.py``): 79-D poses [transl 3, global_orient 3, betas 10, body_pose 63], one item per LEMO frame
of ``data.train_scenes``, evaluated on ``data.test_scenes`` with the PROX SDF grids and PROX's contact parts.

Data: procedural furnished rooms with built-in-body poses (sit / lie / stand) made by the optimisation generator of
``sdjax.data.human_scenes`` and cached by ``sdjax.tasks.human.pose.build_pose_dataset`` (train rooms + unseen
test rooms, seeded).
Model: x = min-max normalised 27-D pose (L = 1), T = 100, L2, PointTransformer over 32768 xyz+rgb room points.
Guidance: SceneDiffuser's pose optimizer -- collision A6 (alpha 1.0) + contact A7 (alpha 0.02, true distances,
downward-normal mask), clip 0.1 before scaling by lambda 2.5 (div_var).
Evaluation: K samples per unseen test room (1000 by default) with and without guidance, same key: APD/std of
translation, parameters and markers, non-collision, contact at 0.02 m. ``--results`` writes
docs/results/pose_scenes.json and renders docs/results_human.md.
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
class PoseData(H.ProxRoute):
    """Data settings.

    Attributes:
      cache_dir: dataset cache root (empty = $SDJAX_CACHE/pose_scenes or ~/.cache/sdjax/pose_scenes).
      n_rooms, n_test, seed, scene_points, candidates, steps, max_splits, gen_points: the dataset
        (:class:`sdjax.tasks.human.pose.PoseDataConfig`).
      use_color: rgb/255 as point features (c_in = 6).
      rotate: random z-rotation of training items (pose and room together).
      sdf_dim: nodes per axis of each room's SDF grid (guidance and the vertex-side non-collision score).
      guide_points: room points used by the contact guidance (a fixed random subset).
      smplx_dir, prox_dir, lemo_dir, gender, train_scenes, test_scenes, frame_interval: the SMPL-X / PROX route
        (:class:`experiments._human.ProxRoute`).
      test_refs: LEMO frames per test scene scored as the reference row.
      (On the PROX route ``scene_points`` is the number of points sampled from each scene mesh.)
    """

    cache_dir: str = ""
    n_rooms: int = 24
    n_test: int = 4
    seed: int = 2023
    scene_points: int = 65536
    candidates: int = 8
    steps: int = 150
    max_splits: int = 2
    gen_points: int = 4096
    use_color: bool = True
    rotate: bool = True
    sdf_dim: int = 128
    guide_points: int = 8192
    test_refs: int = 64


CONFIG = ExperimentConfig(
    name="pose_scenes",
    task="pose",
    diffusion=DiffusionConfig(steps=100, schedule="linear", beta_start=1e-4, beta_end=1e-2, loss="l2",
                              t_sampling="half"),
    model=ModelConfig(d_x=27, horizon=1, encoder="pointtransformer", attention="cross", use_position_embedding=False,
                      c_in=6, n_points=32768, d_model=512, nblocks=4),
    train=TrainConfig(steps=30000, batch_size=128, lr=1e-4, log_every=100, ckpt_every=2000),
    data=PoseData(),
)

PRESETS = {
    # small CPU run: 5 rooms (4 train, 1 unseen test), 2048 model points, a narrow net, lr 1e-3 (300 steps at
    # the full config's 1e-4 left the L2 loss at ~1.0)
    "cpu": {"data.n_rooms": 5, "data.n_test": 1, "data.scene_points": 32768, "data.candidates": 4,
            "data.steps": 60, "data.gen_points": 2048, "data.max_splits": 1, "data.sdf_dim": 128,
            "data.guide_points": 2048,
            # d_model 256: the eps-net's GroupNorm(32) over a single token needs several channels per group
            # (at 64 it keeps 2 values per group and the model cannot learn)
            "model.n_points": 2048, "model.d_model": 256, "model.nblocks": 1, "model.num_heads": 4,
            "model.dim_head": 64, "model.encoder_width": 0.25, "train.batch_size": 16, "train.lr": 1e-3,
            "train.steps": 300, "train.log_every": 25, "train.ckpt_every": 150},
}


def data_config(cfg: ExperimentConfig):
    from sdjax.tasks.human.pose import PoseDataConfig

    d = cfg.data
    return PoseDataConfig(n_rooms=d.n_rooms, n_test=d.n_test, seed=d.seed, scene_points=d.scene_points,
                          candidates=d.candidates, steps=d.steps, max_splits=d.max_splits,
                          gen_points=d.gen_points)


def data_dir(cfg: ExperimentConfig):
    from sdjax.tasks.human.pose import build_pose_dataset

    return build_pose_dataset(data_config(cfg), cfg.data.cache_dir or None, verbose=True)


def train_data(cfg: ExperimentConfig):
    if H.uses_smplx(cfg):
        return H.prox_train_data(cfg, horizon=1, stride=1)
    from sdjax.tasks.human.pose import PoseTrainData, load_pose_split

    rooms = load_pose_split(data_dir(cfg), "train")
    return PoseTrainData(rooms, n_points=cfg.model.n_points, rotate=cfg.data.rotate, use_color=cfg.data.use_color)


def add_eval_arguments(parser) -> None:
    parser.add_argument("--samples", type=int, default=1000, help="samples per test room (K)")
    parser.add_argument("--sample-batch", type=int, default=250, help="samples per sampler call")
    parser.add_argument("--scale", type=float, default=2.5, help="guidance lambda")
    parser.add_argument("--collision-weight", type=float, default=1.0, help="alpha_1 (A6)")
    parser.add_argument("--contact-weight", type=float, default=0.02, help="alpha_2 (A7)")
    parser.add_argument("--scene-point-weight", type=float, default=0.0,
                        help="weight of the scene-point penetration term (an sdjax addition: room points the "
                             "paper's non-collision test puts inside the body); 0 = the paper's A6 + A7 guidance")
    parser.add_argument("--near-points", type=int, default=2048,
                        help="room points nearest the body that the scene-point term looks at")
    parser.add_argument("--contact-near", type=int, default=0,
                        help="A7 over this many room points nearest each body (an sdjax option: the full room cloud's "
                             "nearest distances near the body); 0 = over the fixed random guide subset "
                             "(data.guide_points), the paper's")
    parser.add_argument("--contact-margin", type=float, default=0.0,
                        help="A7 dead zone in metres (an sdjax option): contact vertices within it of the scene are "
                             "not pulled further; 0 = the paper's A7")
    H.add_guide_step_arguments(parser)
    parser.add_argument("--max-rooms", type=int, default=0, help="evaluate the first N test rooms (0 = all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--results", action="store_true",
                        help="write docs/results/pose_scenes.json and docs/results_human.md")


def evaluate(cfg: ExperimentConfig, loaded, args, rooms=None) -> dict:
    """Sample K poses per unseen test room with and without guidance (the same keys) and score them.

    Returns a dict with ``with_guidance`` / ``without_guidance`` (room means of :func:`pose_metrics` plus the mean
    guidance objective terms), ``per_room`` and the settings.
    """
    import jax

    from sdjax.tasks.human import HumanGuidanceWeights
    from sdjax.tasks.human import pose as P
    from sdjax.tasks.human.body import body_name

    d = cfg.data
    H.check_smplx_route(cfg)
    if rooms is None:
        rooms = (H.prox_scenes(cfg, "test", n_refs=d.test_refs) if H.uses_smplx(cfg)
                 else P.load_pose_split(data_dir(cfg), "test"))
    n_max = getattr(args, "max_rooms", 0)
    rooms = rooms[:n_max] if n_max else rooms
    K = int(getattr(args, "samples", 1000))
    bs = max(1, min(int(getattr(args, "sample_batch", 250)), K))
    seed = int(getattr(args, "seed", 0))
    xmin, xmax = H.checkpoint_bounds(loaded)
    w = HumanGuidanceWeights(collision=float(getattr(args, "collision_weight", 1.0)),
                             contact=float(getattr(args, "contact_weight", 0.02)),
                             scene_points=float(getattr(args, "scene_point_weight", 0.0)),
                             near_points=int(getattr(args, "near_points", 2048)),
                             contact_near=int(getattr(args, "contact_near", 0)),
                             contact_margin=float(getattr(args, "contact_margin", 0.0)))
    body = H.route_body(cfg)
    sampler = P.make_room_sampler(loaded.module(), loaded.schedule, body, xmin, xmax,
                                  scale=float(getattr(args, "scale", 2.5)), weights=w,
                                  **H.guide_step_settings(args))
    markers = P.marker_indices(body)
    per_room: list[dict] = []
    timing = {"with_guidance": 0.0, "without_guidance": 0.0}
    for ri, room in enumerate(rooms):
        rng = np.random.default_rng([seed, ri])
        feats = room.features(d.use_color)
        pts = feats[rng.choice(len(feats), cfg.model.n_points, replace=False)][None]
        gpts = room.points[rng.choice(len(room.points), min(d.guide_points, len(room.points)), replace=False)]
        sdf = H.eval_sdf(cfg, room)
        rec = {"room": room.name, "data_poses": int(len(room.poses))}
        if len(room.poses):  # the generator's own poses of this unseen room, as a reference row
            rec["test_data"] = P.pose_metrics(body, room.poses, sdf, room.points, markers, w)
        for name, guided in (("without_guidance", False), ("with_guidance", True)):
            xs = []
            for c0 in range(0, K, bs):
                key = jax.random.fold_in(jax.random.PRNGKey(seed), ri * 100_003 + c0)  # same key in both settings
                t0 = time.perf_counter()
                x = np.asarray(jax.block_until_ready(sampler(pts, sdf, gpts, key, bs, guided, room.points)))[:, 0]
                timing[name] += time.perf_counter() - t0
                xs.append(x)
            xn = np.concatenate(xs)[:K]
            poses = P.denormalize(xn, xmin, xmax)
            m = P.pose_metrics(body, poses, sdf, room.points, markers, w)
            rec[name] = m
            rec.setdefault("_poses", {})[name] = poses
        per_room.append(rec)
    out: dict = {"body": body_name(body), "rooms": len(rooms), "samples_per_room": K,
                 "scale": float(getattr(args, "scale", 2.5)),
                 "alpha_collision": w.collision, "alpha_contact": w.contact,
                 "alpha_scene_points": w.scene_points, "near_points": w.near_points, "contact_near": w.contact_near,
                 "contact_margin": w.contact_margin,
                 **H.guide_step_record(args),
                 "sdf_dim": int(getattr(d, "sdf_dim", 0)), "contact_threshold_m": 0.02,
                 "contact_distance": "true", "markers": int(len(markers)), "model_points": cfg.model.n_points,
                 "train_step": int(getattr(loaded, "step", 0))}
    out.update(H.aggregate_settings(per_room, timing, body_name(body)))
    data_rows = [r["test_data"] for r in per_room if "test_data" in r]
    if data_rows:
        out["test_data"] = H.mean_rows(data_rows)
        out["test_data"]["poses"] = int(sum(r["data_poses"] for r in per_room))
    out["per_room"] = [{k: v for k, v in r.items() if not k.startswith("_")} for r in per_room]
    out["_poses"] = [r["_poses"] for r in per_room]
    out["_rooms"] = rooms
    if getattr(args, "results", False):
        write_results(out, cfg)
    return out


_TABLE_KEYS = ("apd_transl", "std_transl", "apd_params", "std_params", "apd_markers", "std_markers",
               "non_collision", "non_collision_sdf", "contact", "contact_clean", "contact_gap", "objective_collision",
               "objective_contact")


def write_results(out: dict, cfg: ExperimentConfig, path=None, md_path=None) -> dict:
    """Write docs/results/pose_scenes.json (stamped with command, date, machine) and render docs/results_human.md
    (with the motion section of docs/results/motion_scenes.json when it exists)."""
    from pathlib import Path

    from sdjax import results

    rec = results.stamp({k: v for k, v in out.items() if not k.startswith("_")})
    rec["config"] = {"model.n_points": cfg.model.n_points, "model.d_model": cfg.model.d_model,
                     "model.nblocks": cfg.model.nblocks, "model.encoder_width": cfg.model.encoder_width,
                     "data.n_rooms": cfg.data.n_rooms, "data.n_test": cfg.data.n_test,
                     "train.steps": cfg.train.steps, "train.batch_size": cfg.train.batch_size}
    if H.uses_smplx(cfg):
        rec["config"].update({"data.gender": cfg.data.gender, "data.train_scenes": list(cfg.data.train_scenes),
                              "data.test_scenes": list(cfg.data.test_scenes)})
        del rec["config"]["data.n_rooms"], rec["config"]["data.n_test"]
    path = Path(path) if path else results.RESULTS_DIR / "pose_scenes.json"
    results.write_json(path, rec)
    render_human_md(md_path, pose_rec=rec)
    return rec


def render_human_md(md_path=None, *, pose_rec: dict | None = None, motion_rec: dict | None = None):
    """Render docs/results_human.md: the pose section, then the motion section (experiments/motion_scenes.py).

    A record not given is read from docs/results/{pose,motion}_scenes.json when ``md_path`` is the default one.
    """
    import json
    from pathlib import Path

    from sdjax import results

    default = md_path is None
    md_path = Path(md_path) if md_path else results.RESULTS_DIR.parent / "results_human.md"
    recs = {"pose": pose_rec, "motion": motion_rec}
    for name in recs:
        f = results.RESULTS_DIR / f"{name}_scenes.json"
        if recs[name] is None and default and f.exists():
            recs[name] = json.loads(f.read_text())
    parts = []
    if recs["pose"] is not None:
        parts.append(render_markdown(recs["pose"]))
        sweep = results.RESULTS_DIR / "pose_guidance_sweep.json"
        if default and sweep.exists():
            runs = json.loads(sweep.read_text())
            parts += [render_sweep(r) for r in (runs if isinstance(runs, list) else [runs])]
    if recs["motion"] is not None:
        from experiments import motion_scenes

        parts.append(motion_scenes.render_section(recs["motion"]))
    md_path.write_text("\n".join(parts))
    return md_path


SWEEP_KEYS = ("non_collision", "non_collision_sdf", "contact", "contact_clean", "contact_gap", "apd_transl",
              "apd_markers", "objective_collision", "objective_contact", "sample_s")


# the paper's guidance as evaluate() arguments (the defaults of the pose CLI)
PAPER_SETTING = {"guide_units": "normalised", "guide_mode": "div_var", "scale": 2.5, "collision_weight": 1.0,
                  "contact_weight": 0.02, "scene_point_weight": 0.0, "guide_joint_bounds": False, "contact_near": 0,
                  "contact_margin": 0.0}


def sweep_setting_name(row: dict, rec: dict | None = None) -> str:
    """A sweep row's guidance setting in words: "paper (A6 + A7)" or what differs from the paper's guidance.

    Rows of older sweeps hold only ``scene_point_weight``; their lambda and alphas come from the record."""
    rec = rec or {}
    legacy = {"scale": rec.get("scale"), "collision_weight": rec.get("alpha_collision"),
              "contact_weight": rec.get("alpha_contact")}
    diffs = []
    for key, paper in PAPER_SETTING.items():
        v = row.get(key, legacy.get(key))
        if v is None or v == paper:
            continue
        label = {"guide_units": "units", "guide_mode": "mode", "scale": "lambda", "collision_weight": "alpha_1",
                 "contact_weight": "alpha_2", "scene_point_weight": "scene points x",
                 "guide_joint_bounds": "joints", "contact_near": "A7 near points",
                 "contact_margin": "A7 margin"}[key]
        if key == "guide_joint_bounds":
            diffs.append("joints bounded")
        else:
            diffs.append(f"{label} {v:g}" if isinstance(v, float) else f"{label} {v}")
    return "paper (A6 + A7)" if not diffs else "A6 + A7, " + ", ".join(diffs)


def render_sweep(rec: dict) -> str:
    """A guidance sweep (``evals/pose_guidance_sweep.py``) as a markdown section."""
    lines = [f"## Guidance sweep (room SDF grid {rec.get('sdf_dim')}^3)", "",
             f"`{rec.get('command')}` ({rec.get('machine')}, {rec.get('date')}): checkpoint `{rec.get('checkpoint')}` "
             f"step {rec.get('train_step')}, {rec.get('samples_per_room')} samples per unseen room and setting, "
             "the same keys in every setting; sample_s is the sampling time in seconds.", "",
             "| setting | " + " | ".join(SWEEP_KEYS) + " |", "|" + "---|" * (len(SWEEP_KEYS) + 1)]

    def fmt(r):
        return " | ".join("" if r.get(k) is None else H.fmt_metric(k, r[k]) for k in SWEEP_KEYS)

    lines.append(f"| without guidance | {fmt(rec['without_guidance'])} |")
    for r in rec["rows"]:
        lines.append(f"| {sweep_setting_name(r, rec)} | {fmt(r)} |")
    return "\n".join(lines + [""])


def _guide_text(rec: dict) -> str:
    units, mode = rec.get("guide_units", "normalised"), rec.get("guide_mode", "div_var")
    paper = units == "normalised" and mode == "div_var"
    return (f"gradient clipped per {'normalised unit' if units == 'normalised' else 'metre / radian'}, "
            f"{'no variance factor' if mode == 'div_var' else 'times the posterior variance'}"
            + (", guided joint angles kept inside the training range" if rec.get("guide_joint_bounds") else "")
            + (": the paper's step" if paper and not rec.get("guide_joint_bounds")
               else ": an sdjax setting, see below"))


def _scene_term_text(rec: dict) -> str:
    w = rec.get("alpha_scene_points", 0.0)
    if not w:
        return ""
    return (f", scene points {w:g} over the {rec.get('near_points')} room points nearest each body: an sdjax "
            "addition, see below")


def render_markdown(rec: dict) -> str:
    """docs/results_human.md from a pose_scenes.json record (never typed by hand)."""
    lines = ["# Human pose in scenes: results", "",
             "Generated from `docs/results/pose_scenes.json` by `experiments/pose_scenes.py` (`render_markdown`); "
             "do not edit by hand.", "",
             f"Command: `{rec.get('command')}`  ", f"Machine: {rec.get('machine')}, date {rec.get('date')}, "
             f"checkpoint step {rec.get('train_step')}.", "",
             f"Body: **{rec.get('body')}** ({_BODY_TEXT.get(rec.get('body'), '')}). "
             f"{rec.get('rooms')} unseen {_SCENE_TEXT.get(rec.get('body'), '')} x {rec.get('samples_per_room')} "
             "samples, "
             f"guidance lambda {rec.get('scale')} (alpha collision {rec.get('alpha_collision')}, contact "
             f"{rec.get('alpha_contact')}{_scene_term_text(rec)}; {_guide_text(rec)}), contact threshold "
             f"{rec.get('contact_threshold_m')} m by true distance, "
             f"{rec.get('markers')} marker vertices, {rec.get('model_points')} model points"
             + (f", room SDF grid {rec['sdf_dim']}^3." if rec.get("sdf_dim") else "."), "",
             "| metric | without guidance | with guidance | test-room data poses (generator) |", "|---|---|---|---|"]
    lines += H.metric_rows(rec, _TABLE_KEYS)
    lines += ["", "Definitions: APD / std over the K samples of one room for translation (m), the other 24 "
              "parameters (rad) and the marker vertices at zero translation (m); non_collision = fraction of scene "
              "points outside the body (the paper's score); non_collision_sdf = fraction of body vertices with scene "
              "SDF >= 0; contact = fraction of samples with a contact-part vertex within 0.02 m of the room's "
              "surface samples; objective_collision = A6, the mean penetration depth (m) of the penetrating "
              "vertices; objective_contact = A7 (true distance, m, downward-normal mask) against the room's "
              "surface samples. Values are means over samples, then rooms. The last column scores the "
              "generator's own (optimised, checked) poses of the same unseen rooms with the same metrics.", ""]
    w, wo = rec.get("with_guidance", {}), rec.get("without_guidance", {})
    if w.get("non_collision", 1.0) < wo.get("non_collision", 0.0):
        lines += [f"The paper's non_collision score is saturated and slightly lower with guidance "
                  f"({wo['non_collision']:.5f} -> {w['non_collision']:.5f}): the contact term pulls bodies onto "
                  "furniture, so a few room points end up just inside the body, and A6 penalises body vertices "
                  "inside the room SDF, not room points inside the body. The vertex-side score "
                  f"(non_collision_sdf {wo.get('non_collision_sdf', float('nan')):.4f} -> "
                  f"{w.get('non_collision_sdf', float('nan')):.4f}) shows the bodies buried in furniture that "
                  "guidance removes.", ""]
    lines += ["Guidance step. The paper's step is mu <- mu + lambda clip(grad, +-0.1) on the min-max normalised "
              "pose, the same at every denoising step. With room-wide translation bounds (+-4.45 m under the "
              "z-rotation augmentation) that is up to 1.1 m of sideways translation per step, down to the last "
              "one, which a 0.02 m contact threshold cannot survive; and most unguided samples that count as "
              "touching are sunk into the furniture (contact vs contact_clean, which counts contact only when no "
              "vertex is deeper than 0.02 m in the room SDF), so A6 lifting them out costs contact. sdjax's "
              "`--guide-units physical` clips the gradient in metres and radians (the step is then at most "
              "lambda x 0.1 m or rad, mapped back to the normalised pose) and `--guide-joint-bounds` projects the "
              "guided joint angles back into the training range after each step. With `--guide-mode div_var` "
              "(the paper's: the same step size at every denoising step) and lambda 0.5, every step moves at most "
              "5 cm, fine enough for the 0.02 m threshold and, unlike the variance-scaled `--guide-mode normal`, "
              "still there at the last steps: beta~_t is 0 at t = 0 and about 1e-4 just before, so a "
              "variance-scaled step shrinks to millimetres while the sampler's own noise at those steps is a few "
              "centimetres of translation under room-wide bounds, so the guided bodies stop short of the "
              "furniture (contact_gap, the median distance from the contact parts to the room, in the last "
              "sweep below). `python evals/pose_guidance_sweep.py` compares the "
              "settings on the same keys (the sweep tables below; `docs/results/pose_guidance_sweep.json`).", ""]
    if w.get("apd_params", 0.0) > 1.5 * wo.get("apd_params", float("inf")):
        lines += [f"Caveat: guidance spreads the joint angles (apd_params {wo['apd_params']:.3g} -> "
                  f"{w['apd_params']:.3g}, against {rec.get('test_data', {}).get('apd_params', float('nan')):.3g} "
                  "in the data): the guided bodies bend their joints past the data's range to get out of the "
                  "furniture; `--guide-joint-bounds` keeps them inside the training range.", ""]
    if rec.get("alpha_scene_points", 0.0):
        lines += ["Guidance. The paper's A6 penalises body vertices inside the room SDF, while its non-collision "
                  "score counts room points inside the body (by the nearest body vertex's normal). The two "
                  "disagree at furniture edges between vertices, where the SDF grid interpolates box edges, and "
                  "in the gaps between limbs, where a touching room point tests as inside; since A7 pulls bodies "
                  "onto furniture, the paper's guidance alone can lower that score. sdjax adds the scene-point "
                  "term (`sdjax.tasks.human.scene_penetration_loss`: the mean depth of the room points the "
                  "score calls inside, over the room points nearest the body). `--scene-point-weight 0` gives the "
                  "paper's guidance; `python evals/pose_guidance_sweep.py` measures the weight trade-off "
                  "(`docs/results/pose_guidance_sweep.json`).", ""]
    if rec.get("machine") == "cpu":
        lines += ["Status: a smoke-scale CPU run (the settings below: a few rooms, a narrow net, a few hundred "
                  "steps), so the unguided samples are far from the data distribution (compare the APDs with the "
                  "last column); the full configuration runs on a GPU with `bash evals/device/pose_h100.sh`.", ""]
    cfg = rec.get("config", {})
    if cfg:
        lines += ["Run settings: " + ", ".join(f"`{k}={v}`" for k, v in cfg.items()) + ".", ""]
    lines += ["## Per room", "", "| room | data poses | setting | non_collision | non_collision_sdf | contact | "
              "apd_transl | apd_markers |", "|---|---|---|---|---|---|---|---|"]
    for r in rec.get("per_room", []):
        for name in ("without_guidance", "with_guidance"):
            m = r[name]
            lines.append(f"| {r['room']} | {r['data_poses']} | {name} | {m['non_collision']:.4f} | "
                         f"{m['non_collision_sdf']:.4f} | {m['contact']:.3f} | {m['apd_transl']:.3f} | "
                         f"{m['apd_markers']:.3f} |")
    lines += ["", "## Reference (not like-for-like)", "",
              "SceneDiffuser reports pose generation on PROX with SMPL-X (4 test scenes x 1000 samples), with its "
              "contact score computed on squared distances (effectively a 0.141 m threshold, reference 7.4) and a "
              "different body model and scene set. Its numbers are therefore a reference only, not comparable with "
              "the built-in body on procedural rooms above. The project's reference material (the appendix and the "
              "original code notes) does not contain the main-paper pose table, so no PROX value is reproduced "
              "here rather than typed from memory; see the pose-generation table of the CVPR 2023 paper.", ""]
    lines += SMPLX_HOWTO
    return "\n".join(lines)


_BODY_TEXT = {"builtin": "the MuJoCo humanoid of mujoco-mjx's test data, 27-D pose",
              "smplx": "SMPL-X, 79-D pose [transl, global_orient, betas, body_pose], PROX contact parts"}
_SCENE_TEXT = {"builtin": "procedural test room(s)", "smplx": "PROX test scene(s)"}

SMPLX_HOWTO = [
    "## SMPL-X with PROX", "",
    "Each table's Body line names its route; `builtin` is the default (built-in body, procedural rooms). Both "
    "human experiments also run on SMPL-X in the PROX scenes with the LEMO fits (licensed downloads the user "
    "brings; nothing is shipped or fetched):", "",
    "```bash",
    "sdjax-train --exp pose_scenes --smplx-dir ~/data/smplx/models --prox-dir ~/data/prox   # + --preset cpu etc.",
    "sdjax-eval  --exp pose_scenes --ckpt runs/pose_scenes --results",
    "sdjax-train --exp motion_scenes --smplx-dir ~/data/smplx/models --prox-dir ~/data/prox",
    "```", "",
    "`--smplx-dir` holds `SMPLX_{NEUTRAL,MALE,FEMALE}.npz` (or `.pkl`; `--data.gender` picks one, neutral by "
    "default); `--prox-dir` holds `scenes/{scene}.ply`, `cam2world/{scene}.json`, `sdf/{scene}.json` + "
    "`sdf/{scene}_sdf.npy`, `body_segments/{part}.json` and the LEMO fits "
    "`PROX_temporal/PROXD_temp/{scene}_{subject}_{seq}/results/{frame}/000.pkl` (elsewhere with `--lemo-dir`). "
    "Scenes: `--data.train_scenes` / `--data.test_scenes` (the original's 8 / 4 by default). Items are single "
    "frames (poses) or 60-frame windows travelling at least 0.2 m (motions), moved into the PROX world frame by "
    "`cam2world` and centred on the scene; scene points are sampled from the mesh, the SDF is the PROX grid, contact "
    "parts are PROX's body segments, and the guidance (A6-A8) and metrics run on SMPL-X vertices. Giving only one "
    "of the two folders, or folders without these files, stops with a message that lists what is missing. The "
    "checkpoint keeps the folders, so `sdjax-eval` needs no flags (pass them again to point elsewhere). Results "
    "record `\"body\": \"smplx\"`.", ""]


def print_table(rec: dict) -> None:
    print(f"pose_scenes ({rec.get('body')}): {rec.get('rooms')} room(s) x {rec.get('samples_per_room')} samples")
    H.print_metrics(rec, _TABLE_KEYS)


def pose_vertices(poses: np.ndarray, body=None) -> tuple[np.ndarray, np.ndarray]:
    """Body meshes of poses (K, D): (vertices (K, V, 3) m, faces (F, 3)); ``body`` defaults to the built-in body
    (D = 27; an SMPL-X body takes D = 79)."""
    import jax
    import jax.numpy as jnp

    from sdjax.bodies.builtin import load_builtin_body
    from sdjax.tasks.human.body import body_surface

    body = load_builtin_body() if body is None else body
    v = jax.jit(jax.vmap(lambda x: body_surface(body, x)[0]))(jnp.asarray(poses, jnp.float32))
    return np.asarray(v), np.asarray(body.faces)


def pose_figure(room, poses: np.ndarray, out_path=None, *, titles=None, title=None, radius: float = 1.6,
                scene_points: int = 4000, body=None):
    """Bodies of ``poses`` (K, D) in ``room`` (a :class:`~sdjax.tasks.human.pose.PoseRoom` or a PROX scene), one
    panel each, the room cloud cropped to ``radius`` m around each body and below 2 m (no ceiling). Returns the
    figure."""
    from sdjax.viz import figures as F

    v, f = pose_vertices(poses, body)
    low = np.flatnonzero(room.points[:, 2] < room.floor_z + 2.0)
    clouds, colours = [], []
    for ve in v:
        near = low[np.linalg.norm(room.points[low, :2] - ve[:, :2].mean(0), axis=1) < radius]
        near = np.random.default_rng(0).permutation(near)[:scene_points]
        clouds.append(room.points[near])
        colours.append(room.colors[near])
    return F.body_poses(v, f, out_path, scene_points=clouds, scene_colors=colours, cols=min(len(v), 4),
                        titles=titles, title=title)


def figures(cfg: ExperimentConfig, res: dict, out_dir, *, n: int = 4, max_rooms: int = 1) -> list:
    """``poses_<room>_<setting>.png``: the first ``n`` sampled bodies of each test room (first ``max_rooms``) in
    the room (:func:`pose_figure`), with and without guidance."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    paths = []
    body = H.route_body(cfg)
    for room, poses in list(zip(res["_rooms"], res["_poses"]))[:max_rooms]:
        for label, x in poses.items():
            x = np.asarray(x)[:n]
            x = x[np.all(np.isfinite(x), axis=1)]
            if not len(x):
                continue
            path = Path(out_dir) / f"poses_{room.name}_{label}.png"
            fig = pose_figure(room, x, path, titles=[f"sample {i}" for i in range(len(x))],
                              title=f"pose_scenes, {room.name}, {label.replace('_', ' ')}", body=body)
            plt.close(fig)
            paths.append(path)
    return paths
