"""path_scenes: diffusion path planning in furnished indoor scenes (SceneDiffuser section 6 / appendix D.4).

Data: sdjax's procedural scenes (61 scenes, about 6.3k refined shortest paths, 46 train / 15 unseen test), cached
in the original ScanNet path layout; or an existing ScanNet path folder via ``--data.data_dir``.
Model: relative representation (absolute start + deltas normalised from [-0.08, 0.08] m), horizon 32, T = 100,
L2, position embedding, PointTransformer over 32768 xyz+rgb points (128 tokens).
Evaluation: the original rollout (15 fixed frames, collision lambda 1.0, goal lambda 0.2 with A10, env adaption,
success within 0.15 m in <= 150 steps) over every test path, plus A* on the same occupancy grids.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from sdjax.config import DiffusionConfig, ExperimentConfig, ModelConfig, TrainConfig


@dataclasses.dataclass(frozen=True)
class PathData:
    """Data settings.

    Attributes:
      data_dir: an existing ScanNet-path folder (scene/, height/, path/); empty = synthesise into cache_dir.
      cache_dir: synthesis cache root (empty = ~/.cache/sdjax/path_scenes or $SDJAX_CACHE/path_scenes).
      n_scenes, n_test, seed, scene_points: synthesis settings (:class:`sdjax.tasks.path.dataset.SynthConfig`).
      use_color: rgb/255 as point features (c_in = 6).
      rotate: random z-rotation of training items.
      max_test_episodes: evaluate only the first N test paths (0 = all).
    """

    data_dir: str = ""
    cache_dir: str = ""
    n_scenes: int = 61
    n_test: int = 15
    seed: int = 2022
    scene_points: int = 65536
    use_color: bool = True
    rotate: bool = True
    max_test_episodes: int = 0


CONFIG = ExperimentConfig(
    name="path_scenes",
    task="path",
    diffusion=DiffusionConfig(steps=100, schedule="linear", beta_start=1e-4, beta_end=1e-2, loss="l2", t_sampling="half"),
    model=ModelConfig(d_x=2, horizon=32, encoder="pointtransformer", attention="cross", use_position_embedding=True,
                      c_in=6, n_points=32768, d_model=512, nblocks=4),
    train=TrainConfig(steps=60000, batch_size=128, lr=1e-4, log_every=100, ckpt_every=2000),
    data=PathData(),
)

PRESETS = {
    # one-GPU run (evals/device/path_h100.sh): the reference network on 4096 of the 65536 stored points (16
    # PointTransformer tokens). At 32768 points every PointTransformer kNN is a 32768^2 matrix per sample, a few
    # seconds a training step at batch 128; with 4096 a 4-minute budget gives thousands of steps.
    "device": {"model.n_points": 4096},
    # CPU run on the full 61-scene data: a narrow net with a PointNet encoder (8 tokens) on 2048 points (the
    # PointTransformer's N^2 kNN ran at 0.1 steps/s on the shared 2-core CPU); evaluates the first 256 test paths
    "cpu_full": {"model.n_points": 2048, "model.encoder": "pointnet", "model.num_tokens": 8, "model.d_model": 128,
                 "model.nblocks": 2, "model.num_heads": 4, "model.dim_head": 32, "model.encoder_width": 0.5,
                 "train.batch_size": 32, "train.steps": 4000,
                 "train.log_every": 100, "train.ckpt_every": 500, "data.max_test_episodes": 256},
    # small CPU run: 4 scenes, 4096 points (16 PointTransformer tokens), a narrow net
    "cpu": {"data.n_scenes": 4, "data.n_test": 1, "data.scene_points": 16384, "data.max_test_episodes": 16,
            "model.n_points": 4096, "model.d_model": 64, "model.nblocks": 1, "model.num_heads": 2,
            "model.dim_head": 32, "model.encoder_width": 0.25, "train.batch_size": 8, "train.steps": 300,
            "train.log_every": 25, "train.ckpt_every": 150},
}


def data_dir(cfg: ExperimentConfig):
    from sdjax.tasks.path import dataset

    d = cfg.data
    if d.data_dir:
        return d.data_dir
    sc = dataset.SynthConfig(n_scenes=d.n_scenes, n_test=d.n_test, seed=d.seed, n_points=d.scene_points)
    return dataset.build(sc, d.cache_dir or None, verbose=True)


def train_data(cfg: ExperimentConfig):
    from sdjax.tasks.path import dataset
    from sdjax.tasks.path.train_data import PathTrainData

    scenes = dataset.load_split(data_dir(cfg), "train")
    return PathTrainData(scenes, horizon=cfg.model.horizon, n_points=cfg.model.n_points, rotate=cfg.data.rotate,
                         use_color=cfg.data.use_color)


def add_eval_arguments(parser) -> None:
    parser.add_argument("--fixed-frames", type=int, default=15, help="inpainted frames: 1, 7, 15, 23 or 31")
    parser.add_argument("--optimizer-scale", type=float, default=1.0, help="lambda of the collision objective A9")
    parser.add_argument("--planner-scale", type=float, default=0.2, help="lambda of the goal objective")
    parser.add_argument("--objective", default="all_frame_exp",
                        help="goal objective: all_frame_exp (A10), last_frame_l1 (A12), all_frame_l1 (A13), "
                             "last_frame_exp (A14), closest_l1 (A15)")
    parser.add_argument("--collision-mode", default="field", help="field (A9 on a grid) or points (exact A9)")
    parser.add_argument("--method", default="ddpm", help="ddpm or ddim")
    parser.add_argument("--ddim-steps", type=int, default=None)
    parser.add_argument("--guide-steps", type=int, default=1,
                        help="guidance gradient steps per denoising step (1 = the original; try 10 with DDIM 10)")
    parser.add_argument("--no-env-adaption", action="store_true", help="disable the rotated alternatives")
    parser.add_argument("--robot-top", type=float, default=0.6, help="top of the robot band (plan.sh uses 3.0)")
    parser.add_argument("--batch-size", type=int, default=0, help="episodes per batch (0 = all at once)")
    parser.add_argument("--max-episodes", type=int, default=None, help="first N test paths (default: data config)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-astar", action="store_true", help="skip the A* baseline")


def plan_config(args, n_episodes: int):
    from sdjax.tasks.path.planner import PlanConfig

    bs = getattr(args, "batch_size", 0) or n_episodes
    return PlanConfig(fixed_frames=getattr(args, "fixed_frames", 15),
                      collision_scale=getattr(args, "optimizer_scale", 1.0),
                      goal_scale=getattr(args, "planner_scale", 0.2), objective=getattr(args, "objective", "all_frame_exp"),
                      collision_mode=getattr(args, "collision_mode", "field"), method=getattr(args, "method", "ddpm"),
                      ddim_steps=getattr(args, "ddim_steps", None), env_adaption=not getattr(args, "no_env_adaption", False),
                      robot_top=getattr(args, "robot_top", 0.6), batch_size=min(bs, n_episodes),
                      guide_steps=getattr(args, "guide_steps", 1))


def test_episodes(cfg: ExperimentConfig, max_episodes: int | None = None, seed: int = 0):
    from sdjax.tasks.path import dataset, episodes

    n = cfg.data.max_test_episodes if max_episodes is None else max_episodes
    scenes = dataset.load_split(data_dir(cfg), "test")
    return episodes.make_episodes(scenes, n_points=cfg.model.n_points, use_color=cfg.data.use_color, seed=seed,
                                  max_episodes=n or None)


def evaluate(cfg: ExperimentConfig, loaded, args, ep=None) -> dict:
    """Plan every test episode; report success, mean steps (failures = 150), collision rate, path-length ratio vs
    the shortest path, planning wall time, and the A* baseline on the same occupancy grids."""
    from sdjax.tasks.path import episodes as E
    from sdjax.tasks.path import metrics, planner

    if ep is None:
        ep = test_episodes(cfg, getattr(args, "max_episodes", None), getattr(args, "seed", 0))
    pc = plan_config(args, len(ep))
    t0 = time.perf_counter()
    res, wall_rest, first = planner.run_episodes(loaded.module(), loaded.schedule, ep, pc, seed=getattr(args, "seed", 0),
                                                 horizon=cfg.model.horizon)
    total = time.perf_counter() - t0
    out = metrics.summarize(res["success"], res["steps"], res["length"], res["n_invalid"], res["n_steps_run"],
                            ep.shortest, pc.max_steps)
    out.update({"fixed_frames": pc.fixed_frames, "planner_scale": pc.goal_scale, "optimizer_scale": pc.collision_scale,
                "objective": pc.objective, "method": pc.method, "ddim_steps": pc.ddim_steps,
                "env_adaption": pc.env_adaption, "batch_size": pc.batch_size, "guide_steps": pc.guide_steps,
                # wall_s: all episodes including the one compile; a single batch has no separate steady-state time
                "wall_s": total, "first_batch_s": first, "later_batches_s": wall_rest})
    if not getattr(args, "no_astar", False):
        out.update(E.astar_baseline(ep))
    out["_result"] = res
    out["_episodes"] = ep
    return out


def figures(cfg: ExperimentConfig, res: dict, out_dir, *, label: str | None = None, max_scenes: int = 2) -> list:
    """``paths_[<label>_]<scene>.png``: the executed paths of each test scene (first ``max_scenes``) over its top
    view, green where the robot reached the goal, red where it did not; start dot, goal star."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    from sdjax.viz import figures as F

    ep, r = res["_episodes"], res["_result"]
    setting = (f"collision lambda {res.get('optimizer_scale')}, goal lambda {res.get('planner_scale')}"
               f" ({res.get('method')})")
    paths = []
    for s in np.unique(ep.scene_idx)[:max_scenes]:
        sel = np.flatnonzero(ep.scene_idx == s)
        pts = np.asarray(ep.points[s])
        col = (pts[:, 3:6] * 255).clip(0, 255).astype(np.uint8) if pts.shape[1] >= 6 else None
        name = ep.names[s]
        path = Path(out_dir) / f"paths_{label + '_' if label else ''}{name}.png"
        succ = np.asarray(r["success"])[sel]
        fig = F.path_topview(np.asarray(r["traj"])[sel], path, scene_points=pts[:, :3], scene_colors=col,
                             success=succ, goals=ep.goal[sel],
                             title=f"{name}: {int(succ.sum())}/{len(sel)} reached\n{setting}")
        plt.close(fig)
        paths.append(path)
    return paths


def print_table(rec: dict) -> None:
    keys = ("episodes", "success", "avg_steps", "collision_rate", "path_length_ratio", "astar_success", "wall_s")
    print("  ".join(f"{k}={rec[k]:.4g}" if isinstance(rec.get(k), float) else f"{k}={rec.get(k)}" for k in keys))
