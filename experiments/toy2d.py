"""toy2d: ring-following 2-D trajectories conditioned on a point cloud, with goal guidance (CPU, minutes).

Proves the core end to end: a PointNet scene encoder, the eps-network with position embedding, frame-0
inpainting, L2 training with antithetic timesteps, and a guided sampler that is one XLA program.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from sdjax import diffusion
from sdjax.config import DiffusionConfig, ExperimentConfig, ModelConfig, TrainConfig
from sdjax.tasks import toy2d as task


@dataclasses.dataclass(frozen=True)
class Toy2dData:
    num_scenes: int = 256
    num_points: int = 128
    test_scenes: int = 32
    seed: int = 0


CONFIG = ExperimentConfig(
    name="toy2d",
    task="toy2d",
    diffusion=DiffusionConfig(steps=50, schedule="linear", beta_start=1e-4, beta_end=0.2, loss="l2"),
    model=ModelConfig(d_x=2, horizon=8, encoder="pointnet", use_position_embedding=True, n_points=128,
                      d_model=128, nblocks=2, num_heads=4, dim_head=32, encoder_width=0.25, num_tokens=4,
                      dropout=0.0),
    train=TrainConfig(steps=3000, batch_size=64, lr=3e-4, log_every=50, ckpt_every=1000),
    data=Toy2dData(),
)

PRESETS = {
    "demo": {"train.steps": 1500},
    "tiny": {"train.steps": 60, "model.d_model": 32, "model.nblocks": 1, "model.num_heads": 2, "model.dim_head": 16,
             "train.batch_size": 16, "train.log_every": 10, "train.ckpt_every": 30, "data.num_scenes": 16},
}


def train_data(cfg: ExperimentConfig) -> task.RingData:
    d = cfg.data
    return task.RingData(task.make_scenes(d.num_scenes, d.num_points, d.seed), cfg.model.horizon)


def add_eval_arguments(parser) -> None:
    parser.add_argument("--samples-per-scene", type=int, default=8, help="samples drawn for each test scene")
    parser.add_argument("--guidance-scale", type=float, default=0.2, help="lambda of the goal objective")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed")


def evaluate(cfg: ExperimentConfig, loaded, args) -> dict:
    """Sample on unseen ring scenes with and without goal guidance; report ring error and goal distance."""
    from sdjax.sampling import make_sampler

    d = cfg.data
    scenes = task.make_scenes(d.test_scenes, d.num_points, d.seed + 10_000)
    k = getattr(args, "samples_per_scene", 8)
    lam = getattr(args, "guidance_scale", 0.2)
    rng = np.random.default_rng(getattr(args, "seed", 0))
    idx = np.repeat(np.arange(d.test_scenes), k)
    b = len(idx)
    a0 = rng.uniform(0, 2 * np.pi, size=b)
    start = task.arc(scenes.centers[idx], scenes.radii[idx], a0, 1)
    # goals: a point on the ring a quarter turn ahead of the start, which the unguided walk would not reach
    ahead = task.arc(scenes.centers[idx], scenes.radii[idx], a0 + np.pi / 2, 1)[:, 0]
    L = cfg.model.horizon
    values = np.zeros((b, L, 2), np.float32)
    values[:, 0] = start[:, 0]
    mask = np.zeros((b, L, 2), bool)
    mask[:, 0] = True
    obs = diffusion.Observation(values=jnp.asarray(values), mask=jnp.asarray(mask))
    points = jnp.asarray(scenes.points[idx])
    extra = {"goal": jnp.asarray(ahead, jnp.float32)}
    module = loaded.module()
    out: dict = {"scenes": int(d.test_scenes), "samples": int(b), "guidance_scale": lam}
    for name, guides in (
        ("without_guidance", ()),
        ("with_guidance", (diffusion.Guide(task.goal_objective, scale=lam, clip=None),)),
    ):
        sampler = make_sampler(module, loaded.schedule, guides=guides)
        key = jax.random.PRNGKey(getattr(args, "seed", 0))
        x = jax.block_until_ready(sampler(points, extra, key, (b, L, 2), obs))  # compile + run
        t0 = time.perf_counter()
        x = np.asarray(jax.block_until_ready(sampler(points, extra, key, (b, L, 2), obs)))
        dt = time.perf_counter() - t0
        out[name] = {
            "ring_error_m": float(task.ring_error(x, scenes.centers[idx], scenes.radii[idx]).mean()),
            "goal_distance_m": float(np.linalg.norm(x[:, -1] - ahead, axis=-1).mean()),
            "sample_s": dt,
        }
        out.setdefault("_samples", {})[name] = x
    out["_scenes"] = scenes
    out["_idx"] = idx
    out["_goal"] = ahead
    return out


def print_table(rec: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"toy2d on {rec['scenes']} unseen ring scenes x {rec['samples'] // rec['scenes']} samples "
                    f"(lambda = {rec['guidance_scale']})")
    t.add_column("sampling")
    t.add_column("ring error (mm)", justify="right")
    t.add_column("goal distance (mm)", justify="right")
    t.add_column("sample time (s)", justify="right")
    for name in ("without_guidance", "with_guidance"):
        r = rec[name]
        t.add_row(name.replace("_", " "), f"{1000 * r['ring_error_m']:.1f}", f"{1000 * r['goal_distance_m']:.1f}",
                  f"{r['sample_s']:.3f}")
    Console().print(t)


def viewer_file(res: dict, path, scene: int = 0):
    """Write the guided samples of test scene ``scene`` with its ring cloud as an sdjax ``path`` result (for
    ``sdjax-view``); returns the path."""
    from sdjax.viz import save_result

    sel = res["_idx"] == scene
    x = res["_samples"]["with_guidance"][sel]
    save_result(path, "path", path=x, goal=res["_goal"][sel], start=x[:, 0],
                scene_points=res["_scenes"].points[scene], scene_id=np.array([f"ring {scene}"] * len(x)))
    return path


def figures(cfg: ExperimentConfig, res: dict, out_dir) -> list:
    """A grid of test scenes: ring cloud, unguided samples (blue), guided samples (orange), goal (star); and the
    guided samples of the first scene as ``toy2d_samples.npz`` for the viewer (:func:`viewer_file`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pathlib import Path

    scenes, idx, goal = res["_scenes"], res["_idx"], res["_goal"]
    fig, axes = plt.subplots(2, 4, figsize=(12, 6))
    for s, ax in enumerate(axes.flat):
        ax.scatter(scenes.points[s, :, 0], scenes.points[s, :, 1], s=2, c="0.6")
        sel = np.nonzero(idx == s)[0][:4]
        for name, col in (("without_guidance", "tab:blue"), ("with_guidance", "tab:orange")):
            for j in sel:
                xy = res["_samples"][name][j]
                ax.plot(xy[:, 0], xy[:, 1], "-o", ms=2, c=col, lw=1)
        ax.scatter(goal[sel, 0], goal[sel, 1], marker="*", s=80, c="k")
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    axes.flat[0].plot([], [], c="tab:blue", label="no guidance")
    axes.flat[0].plot([], [], c="tab:orange", label="goal guidance")
    axes.flat[0].legend(loc="lower left", fontsize=7)
    fig.suptitle("toy2d: samples on unseen ring scenes (frame 0 inpainted)")
    fig.tight_layout()
    path = Path(out_dir) / "toy2d_samples.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path, viewer_file(res, Path(out_dir) / "toy2d_samples.npz")]
