"""The synthetic path-planning dataset: procedural scenes + navigation graphs + refined shortest paths, cached on
disk in the original ScanNet path layout (:mod:`sdjax.data.scannet_path`).

Defaults mirror the paper: 61 scenes, about 6.3k paths of 32-120 steps, 46 train and 15 unseen test scenes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from sdjax.data import indoor_scenes, navgraph, scannet_path

DEFAULT_CACHE = Path(os.environ.get("SDJAX_CACHE", Path.home() / ".cache" / "sdjax")) / "path_scenes"


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """Synthesis settings (every field is part of the cache key).

    Attributes:
      n_scenes: number of scenes; the last ``n_test`` are the unseen test scenes.
      n_test: test scenes.
      seed: master seed; scene k uses ``np.random.default_rng([seed, k])``.
      n_points: stored surface samples per scene (the task draws 32768 of them).
      node_spacing: Poisson-disk spacing of graph nodes, metres.
      max_nodes: nodes per scene at most.
      nend_each_start: goals drawn per start node.
      robot_radius, robot_bottom, robot_top: robot cylinder (m) used for free space.
    """

    n_scenes: int = 61
    n_test: int = 15
    seed: int = 2022
    n_points: int = 65536
    node_spacing: float = 1.0
    max_nodes: int = 28
    nend_each_start: int = 6
    robot_radius: float = 0.08
    robot_bottom: float = 0.1
    robot_top: float = 0.6

    def key(self) -> str:
        import hashlib

        return hashlib.sha1(json.dumps(dataclasses.asdict(self), sort_keys=True).encode()).hexdigest()[:10]


def scene_names(cfg: SynthConfig) -> tuple[list[str], list[str]]:
    """Train and test scan ids; test scans are numbered >= 600 so :func:`scannet_path.original_split` agrees."""
    n_train = cfg.n_scenes - cfg.n_test
    if n_train < 0 or cfg.n_test < 0:
        raise ValueError(f"n_test: expected 0 <= n_test <= n_scenes, got {cfg.n_test} of {cfg.n_scenes}")
    train = [f"scene{k:04d}_00" for k in range(n_train)]
    test = [f"scene{600 + k:04d}_00" for k in range(cfg.n_test)]
    return train, test


def synth_one(cfg: SynthConfig, index: int, name: str):
    """Build scene ``index``: returns (IndoorScene, height dict, graph node_link dict, paths)."""
    rng = np.random.default_rng([cfg.seed, index])
    sc = indoor_scenes.generate_scene(rng, name=name, n_points=cfg.n_points)
    hm = indoor_scenes.height_map(sc.points, sc.semantic)
    band = indoor_scenes.band_points(sc.points, hm, cfg.robot_bottom, cfg.robot_top)
    cl = navgraph.clearance(band[:, :2], sc.bounds)
    G = navgraph.build_graph(cl, rng, radius=cfg.robot_radius, spacing=cfg.node_spacing, max_nodes=cfg.max_nodes)
    paths = navgraph.generate_paths(G, rng, nend_each_start=cfg.nend_each_start)
    return sc, hm, navgraph.graph_to_node_link(G), paths


def _cpu_worker() -> None:
    """Process-pool initializer: synthesis is NumPy work; keep any JAX use in workers off the accelerator."""
    import jax

    jax.config.update("jax_platforms", "cpu")


def _synth_write(cfg: SynthConfig, out: Path, k: int, name: str) -> dict:
    """Synthesise scene ``k`` (seeded by its index, so any process order gives the same files) and write it."""
    sc, hm, graph, paths = synth_one(cfg, k, name)
    scannet_path.write_scene(out, name, sc.scannet_array(), hm, paths, graph)
    return {"scan": name, "nodes": len(graph["nodes"]), "edges": len(graph["links"]), "paths": len(paths),
            "mean_len": float(np.mean([len(p) for _, p in paths])) if paths else 0.0}


def build(cfg: SynthConfig = SynthConfig(), cache_dir: str | os.PathLike | None = None, *, verbose: bool = False,
          workers: int | None = None) -> Path:
    """Synthesise (or reuse) the dataset; returns its folder ``cache_dir/<cfg.key()>``.

    A ``meta.json`` with the config, the split and per-scene statistics is written last, so a folder with a
    ``meta.json`` is complete. ``workers``: processes (default ``$SDJAX_WORKERS`` or 1); every scene is seeded by
    its index, so the files do not depend on the number of workers.
    """
    root = Path(cache_dir) if cache_dir is not None else DEFAULT_CACHE
    out = root / cfg.key()
    if (out / "meta.json").exists():
        return out
    train, test = scene_names(cfg)
    names = train + test
    workers = int(workers or os.environ.get("SDJAX_WORKERS", 1))
    t0 = time.perf_counter()
    if workers > 1:
        import concurrent.futures as cf
        import multiprocessing as mp

        with cf.ProcessPoolExecutor(min(workers, len(names)), mp_context=mp.get_context("spawn"),
                                   initializer=_cpu_worker) as ex:
            futs = [ex.submit(_synth_write, cfg, out, k, n) for k, n in enumerate(names)]
            stats = []
            for f in futs:
                stats.append(f.result())
                if verbose:
                    print(f"{stats[-1]['scan']}: {stats[-1]} ({time.perf_counter() - t0:.1f} s)")
    else:
        stats = []
        for k, name in enumerate(names):
            stats.append(_synth_write(cfg, out, k, name))
            if verbose:
                print(f"{name}: {stats[-1]} ({time.perf_counter() - t0:.1f} s)")
    meta = {"config": dataclasses.asdict(cfg), "train": train, "test": test, "scenes": stats,
            "n_paths": int(sum(s["paths"] for s in stats)), "synth_s": time.perf_counter() - t0}
    tmp = out / "meta.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2))
    os.replace(tmp, out / "meta.json")
    return out


def load_meta(data_dir: str | os.PathLike) -> dict:
    f = Path(data_dir) / "meta.json"
    if not f.exists():
        raise FileNotFoundError(f"{f} not found: build the dataset with sdjax.tasks.path.dataset.build(...)")
    return json.loads(f.read_text())


@dataclasses.dataclass(frozen=True)
class CenteredScene:
    """A scan moved to the original's ``NormalizeToCenterPath`` frame: xy at the bounding-box centre, z at the 1st
    percentile of the scene z. ``offset`` (3,) was subtracted from every position (points, paths, height map)."""

    name: str
    points: np.ndarray  # (N, 3) float32
    colors: np.ndarray  # (N, 3) float32 0-255
    semantic: np.ndarray  # (N,) int32
    height: dict  # height map dict in the centred frame
    paths: list  # [(ids, (L, 2) float32)] centred
    offset: np.ndarray  # (3,)


def center_scene(s: scannet_path.PathScene) -> CenteredScene:
    lo, hi = s.points[:, :2].min(0), s.points[:, :2].max(0)
    off = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, np.percentile(s.points[:, 2], 1)], np.float64)
    h = dict(s.height)
    h["height"] = (np.asarray(h["height"], np.float64) - off[2]).astype(np.float32)
    h["minx"], h["maxx"] = h["minx"] - off[0], h["maxx"] - off[0]
    h["miny"], h["maxy"] = h["miny"] - off[1], h["maxy"] - off[1]
    return CenteredScene(
        name=s.name, points=(s.points - off).astype(np.float32), colors=s.colors.astype(np.float32),
        semantic=s.semantic, height=h, paths=[(ids, (p - off[:2]).astype(np.float32)) for ids, p in s.paths],
        offset=off,
    )


def load_split(data_dir: str | os.PathLike, split: str) -> list[CenteredScene]:
    """Load and centre the scans of ``split`` ("train" or "test"); uses meta.json when present, else the original
    scan-number rule."""
    if split not in ("train", "test"):
        raise ValueError(f"split: expected 'train' or 'test', got {split!r}")
    d = Path(data_dir)
    if (d / "meta.json").exists():
        scans = load_meta(d)[split]
    else:
        scans = scannet_path.original_split(scannet_path.list_scans(d))[0 if split == "train" else 1]
    if not scans:
        raise ValueError(f"{d}: no {split} scans")
    return [center_scene(scannet_path.load_scene(d, s)) for s in scans]
