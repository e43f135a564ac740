"""PROX scenes and LEMO sequences as arrays for the human tasks (file reading only; see :mod:`sdjax.data.prox`).

- :func:`prox_layout_problems` lists what a PROX / LEMO folder lacks for a set of scenes (the experiments turn it
  into an error that says what was expected and where).
- :func:`sample_prox_scene` samples surface points (area-uniform, seeded) and their colours from
  ``scenes/{scene}.ply``, in the PROX world frame (metres).
- :func:`load_lemo_sequences` reads every ``{scene}_{subject}_{seq}/results/{frame}/000.pkl`` fit of a scene,
  grouped by sequence in frame order, keeping the 79-D pose keys (camera coordinates, as stored).
"""

from __future__ import annotations

import glob
import os

import numpy as np

from sdjax.data.prox import LEMO_KEYS, PROX_BODY_PARTS, list_lemo_frames, load_lemo_frame, load_prox_mesh

__all__ = ["PROX_LAYOUT", "prox_layout_problems", "sample_prox_scene", "load_lemo_sequences"]

PROX_LAYOUT = ("PROX folder layout: scenes/{scene}.ply, cam2world/{scene}.json, sdf/{scene}.json + "
               "sdf/{scene}_sdf.npy, body_segments/{part}.json (back, gluteus, L_Hand, R_Hand, L_Leg, R_Leg, "
               "thighs); LEMO fits {lemo}/PROX_temporal/PROXD_temp/{scene}_{subject}_{seq}/results/{frame}/000.pkl "
               "(or {lemo}/PROXD_temp/... or {lemo}/{scene}_...)")


def prox_layout_problems(prox_dir: str, scenes, lemo_dir: str | None = None) -> list[str]:
    """Missing files for ``scenes`` under ``prox_dir`` (and LEMO fits under ``lemo_dir``, default ``prox_dir``).

    Returns a list of human-readable problems (empty when everything is there).
    """
    lemo_dir = lemo_dir or prox_dir
    if not os.path.isdir(prox_dir):
        return [f"{prox_dir} is not a folder"]
    out = []
    for p in PROX_BODY_PARTS:
        f = os.path.join(prox_dir, "body_segments", f"{p}.json")
        if not os.path.isfile(f):
            out.append(f"missing {f}")
    for s in scenes:
        for rel in (f"scenes/{s}.ply", f"cam2world/{s}.json", f"sdf/{s}.json", f"sdf/{s}_sdf.npy"):
            f = os.path.join(prox_dir, rel)
            if not os.path.isfile(f):
                out.append(f"missing {f}")
        roots = [lemo_dir, os.path.join(lemo_dir, "PROXD_temp"), os.path.join(lemo_dir, "PROX_temporal", "PROXD_temp")]
        if not any(glob.glob(os.path.join(r, f"{s}_*", "results", "*", "000.pkl")) for r in roots):
            out.append(f"no LEMO fits for scene {s} ({s}_<subject>_<seq>/results/<frame>/000.pkl under {lemo_dir}, "
                       "its PROXD_temp/ or PROX_temporal/PROXD_temp/)")
    return out


def sample_prox_scene(prox_dir: str, scene: str, n_points: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n_points`` area-uniform surface samples of the scene mesh: points (N, 3) float32 m (PROX world frame) and
    colours (N, 3) uint8 (the mean of the sampled face's vertex colours; grey if the mesh has none)."""
    import trimesh

    v, f, c = load_prox_mesh(prox_dir, scene)
    if len(f) == 0:
        raise ValueError(f"{prox_dir}/scenes/{scene}.ply: expected a triangle mesh, got no faces")
    mesh = trimesh.Trimesh(v, f, process=False)
    pts, fi = trimesh.sample.sample_surface(mesh, int(n_points), seed=np.random.default_rng([seed, 7]))
    if c is None:
        col = np.full((len(pts), 3), 128, np.uint8)
    else:
        col = np.asarray(c, np.float64)[f[fi]].mean(1).round().astype(np.uint8)
    return np.asarray(pts, np.float32), col


def load_lemo_sequences(lemo_dir: str, scene: str, frame_interval: int = 1) -> list[tuple[str, dict]]:
    """Every LEMO sequence of ``scene``: ``[(sequence name, {key: (F, n) float32})]`` for the 79-D pose keys
    (transl 3, global_orient 3, betas 10, body_pose 63; camera coordinates), frames in order, every
    ``frame_interval``-th frame."""
    if frame_interval < 1:
        raise ValueError(f"frame_interval: expected >= 1, got {frame_interval}")
    groups: dict[str, list[str]] = {}
    for path in list_lemo_frames(lemo_dir, scene):
        seq = os.path.basename(os.path.dirname(os.path.dirname(os.path.dirname(path))))
        groups.setdefault(seq, []).append(path)
    out = []
    for seq in sorted(groups):
        fits = [load_lemo_frame(p) for p in sorted(groups[seq])[::frame_interval]]
        out.append((seq, {k: np.stack([fit[k] for fit in fits]).astype(np.float32) for k in LEMO_KEYS}))
    return out
