"""The SMPL-X / PROX route of the human tasks: scenes with their LEMO bodies, and training batches.

Frames. A LEMO fit is in camera coordinates; it is moved into the PROX world frame by ``cam2world`` (SMPL-X rotates
about the pelvis, :func:`sdjax.bodies.smplx_body.transform_smplx_poses`), then the scene and its bodies are shifted
by the scene's centre ``offset`` (xy centre of the sampled points' bounding box, z at their 1st percentile; the
original's ``NormalizeToCenter``): ``x_scene = x_world - offset``. The scene's SDF grid (PROX ``sdf/``) is shifted
with it, so it is queried in the same frame.

Items. A pose item is one frame (79-D, :mod:`sdjax.bodies.smplx_body`); a motion item a window of ``horizon``
consecutive frames of one sequence whose first and last translations are at least ``min_travel`` m apart (the
original's ``start_end_dist_threshold``). Items are min-max normalised to [-1, 1] per dimension with bounds fitted on
the training items (and their z-rotations when training rotates); a training item and its scene's points rotate
together about z by a uniform angle (``RandomRotation``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sdjax.bodies.smplx_body import SMPLX_POSE_DIM, SMPLXBody, rotate_smplx_poses_z, transform_smplx_poses
from sdjax.data.scene_sdf import SceneSDF

__all__ = ["ProxScene", "load_prox_scene", "window_starts", "ProxTrainData", "scene_offset"]


@dataclasses.dataclass(frozen=True)
class ProxScene:
    """One PROX scene in its centred frame, with its LEMO bodies.

    Attributes:
      name: scene name. points: (N, 3) float32 surface samples, m. colors: (N, 3) uint8 rgb.
      offset: (3,) the world position of the scene frame's origin, m (x_scene = x_world - offset).
      frames: (F, 79) float32 every loaded LEMO frame of the scene (scene frame), sequences concatenated.
      seq_id: (F,) int32 sequence index of each frame. seq_names: the sequences' names.
      sdf: the scene SDF in the scene frame (None when not loaded).
      poses: reference items for evaluation rows -- (K, 79) frames or (K, T, 79) windows (K = 0 when none were
        asked for). kind: (K,) their sequence names.
    """

    name: str
    points: np.ndarray
    colors: np.ndarray
    offset: np.ndarray
    frames: np.ndarray
    seq_id: np.ndarray
    seq_names: tuple
    sdf: SceneSDF | None = None
    poses: np.ndarray | None = None
    kind: np.ndarray | None = None
    floor_z: float = 0.0  # the centred frame puts the floor (1st-percentile height) at z = 0

    def features(self, use_color: bool = True) -> np.ndarray:
        """(N, 6) xyz + rgb/255 (or (N, 3) xyz) float32."""
        if not use_color:
            return self.points.astype(np.float32)
        return np.concatenate([self.points, self.colors / 255.0], 1).astype(np.float32)


def scene_offset(points: np.ndarray) -> np.ndarray:
    """(3,) centre of a scene's points (N, 3): xy bounding-box centre, z at the 1st percentile."""
    p = np.asarray(points, np.float64)
    return np.array([(p[:, 0].min() + p[:, 0].max()) / 2, (p[:, 1].min() + p[:, 1].max()) / 2,
                     np.percentile(p[:, 2], 1)])


def window_starts(seq_id: np.ndarray, transl: np.ndarray, horizon: int, *, stride: int = 1,
                  min_travel: float = 0.0) -> np.ndarray:
    """Start frames (n,) int64 of ``horizon``-frame windows inside one sequence each, every ``stride`` frames,
    whose first and last translations (transl (F, 3)) are ``min_travel`` m apart or more."""
    seq_id = np.asarray(seq_id)
    F = len(seq_id)
    if F < horizon:
        return np.zeros(0, np.int64)
    s = np.arange(0, F - horizon + 1, max(1, stride))
    e = s + horizon - 1
    ok = seq_id[s] == seq_id[e]
    if min_travel > 0:
        ok &= np.linalg.norm(transl[e] - transl[s], axis=1) >= min_travel
    return s[ok].astype(np.int64)


def load_prox_scene(prox_dir: str, scene: str, body: SMPLXBody, *, lemo_dir: str | None = None,
                    n_points: int = 65536, seed: int = 0, frame_interval: int = 1, with_sdf: bool = False,
                    horizon: int = 1, min_travel: float = 0.0, n_refs: int = 0) -> ProxScene:
    """Load one PROX scene (points sampled from its mesh) and its LEMO frames in the centred scene frame.

    Args:
      prox_dir: the PROX folder. scene: scene name. body: the SMPL-X body (its pelvis moves the fits).
      lemo_dir: the LEMO folder (default ``prox_dir``). n_points: surface samples. seed: sampling seed.
      frame_interval: keep every n-th frame of each sequence. with_sdf: also load the SDF grid (evaluation).
      horizon, min_travel: the windows of the reference items (horizon 1 = single frames).
      n_refs: reference items kept in ``poses`` (evenly spaced; 0 = none).
    """
    from sdjax.data.prox import load_cam2world, load_prox_sdf
    from sdjax.data.prox_scenes import load_lemo_sequences, sample_prox_scene

    pts, col = sample_prox_scene(prox_dir, scene, n_points, seed)
    off = scene_offset(pts)
    T = load_cam2world(prox_dir, scene)
    frames, seq_id, names = [], [], []
    for i, (name, fit) in enumerate(load_lemo_sequences(lemo_dir or prox_dir, scene, frame_interval)):
        x = np.concatenate([fit["transl"], fit["global_orient"], fit["betas"], fit["body_pose"]], 1)
        frames.append(transform_smplx_poses(body, x, T[:3, :3], T[:3, 3] - off))
        seq_id.append(np.full(len(x), i, np.int32))
        names.append(name)
    frames = np.concatenate(frames).astype(np.float32)
    seq_id = np.concatenate(seq_id)
    sdf = None
    if with_sdf:
        g = load_prox_sdf(prox_dir, scene)
        sdf = SceneSDF(lo=np.asarray(g.lo - off, np.float32), hi=np.asarray(g.hi - off, np.float32),
                       values=g.values, align_corners=g.align_corners)
    poses = np.zeros((0, SMPLX_POSE_DIM) if horizon == 1 else (0, horizon, SMPLX_POSE_DIM), np.float32)
    kind = np.zeros(0, str)
    if n_refs:
        starts = window_starts(seq_id, frames[:, :3], horizon, min_travel=min_travel)
        pick = starts[np.unique(np.linspace(0, len(starts) - 1, min(n_refs, len(starts))).round().astype(int))] \
            if len(starts) else starts
        idx = pick[:, None] + np.arange(horizon)[None]
        poses = frames[idx][:, 0] if horizon == 1 else frames[idx]
        kind = np.asarray([names[seq_id[s]] for s in pick], dtype=str)
    return ProxScene(name=scene, points=pts, colors=col, offset=off.astype(np.float32), frames=frames,
                     seq_id=seq_id, seq_names=tuple(names), sdf=sdf, poses=poses, kind=kind)


class ProxTrainData:
    """``batch(rng, B)`` -> {'x' (B, T, 79) normalised, 'points' (B, N, C)} (+ 'obs_values'/'obs_mask', the first
    frame, with ``observation``) float32 for :func:`sdjax.train.train`.

    Args:
      scenes: training scenes. body: the SMPL-X body (pelvis-aware rotation). n_points: points per item.
      horizon: frames per item (1 = poses). stride / min_travel: motion windows (:func:`window_starts`).
      rotate: z-rotation augmentation. use_color: c = 6 (else 3). observation: give the first frame.
      xmin, xmax: (79,) bounds (default: fitted on the items, with rotations when ``rotate``).
    """

    def __init__(self, scenes: list[ProxScene], body: SMPLXBody, *, n_points: int, horizon: int = 1,
                 stride: int = 1, min_travel: float = 0.0, rotate: bool = True, use_color: bool = True,
                 observation: bool = False, xmin=None, xmax=None, n_angles: int = 16, margin: float = 0.05):
        self.body, self.n_points, self.horizon = body, n_points, int(horizon)
        self.rotate, self.use_color, self.observation = rotate, use_color, observation
        items = []
        for i, s in enumerate(scenes):
            if len(s.points) < n_points:
                raise ValueError(f"scene {s.name}: {len(s.points)} points < n_points = {n_points}")
            st = window_starts(s.seq_id, s.frames[:, :3], self.horizon, stride=stride, min_travel=min_travel)
            items.append(np.stack([np.full(len(st), i), st], 1))
        self.items = np.concatenate(items) if items else np.zeros((0, 2), np.int64)
        if not len(self.items):
            raise ValueError(f"PROX training data: no {'frames' if self.horizon == 1 else f'{self.horizon}-frame '}"
                             f"{'' if self.horizon == 1 else f'windows travelling >= {min_travel} m'} in scenes "
                             f"{[s.name for s in scenes]}")
        self.scenes = scenes
        self.feats = [s.features(use_color) for s in scenes]
        if xmin is None or xmax is None:
            xmin, xmax = self._fit_bounds(n_angles, margin)
        self.xmin, self.xmax = np.asarray(xmin, np.float32), np.asarray(xmax, np.float32)

    def _items(self, idx: np.ndarray) -> np.ndarray:
        """(len(idx), T, 79) float64 frames of items ``idx``."""
        sc, st = self.items[idx, 0], self.items[idx, 1]
        return np.stack([self.scenes[s].frames[a:a + self.horizon] for s, a in zip(sc, st)]).astype(np.float64)

    def _rotate(self, x: np.ndarray, theta: np.ndarray) -> np.ndarray:
        from sdjax.data.human_motion import unwrap_rotvec

        out = rotate_smplx_poses_z(self.body, x, theta)
        if self.horizon > 1:
            out[:, :, 3:6] = unwrap_rotvec(out[:, :, 3:6])
        return out

    def _fit_bounds(self, n_angles: int, margin: float, max_items: int = 4096):
        rng = np.random.default_rng(0)
        idx = np.arange(len(self.items))
        if len(idx) > max_items:
            idx = np.sort(rng.choice(idx, max_items, replace=False))
        x = self._items(idx)
        allx = [x.reshape(-1, SMPLX_POSE_DIM)]
        if self.rotate:
            for th in np.linspace(-np.pi, np.pi, n_angles, endpoint=False):
                allx.append(self._rotate(x, np.full(len(x), th)).reshape(-1, SMPLX_POSE_DIM))
        allx = np.concatenate(allx + [np.concatenate([s.frames for s in self.scenes]).astype(np.float64)])
        lo, hi = allx.min(0), allx.max(0)
        pad = margin * (hi - lo) + 1e-3
        return lo - pad, hi + pad

    def __len__(self) -> int:
        return len(self.items)

    def normalize(self, x):
        """Items (..., 79) -> [-1, 1] per dimension."""
        return 2.0 * (x - self.xmin) / (self.xmax - self.xmin) - 1.0

    def metadata(self) -> dict:
        return {"xmin": self.xmin.tolist(), "xmax": self.xmax.tolist(), "n_items": int(len(self.items)),
                "n_rooms": len(self.scenes), "body": "smplx", "gender": self.body.gender, "frames": self.horizon,
                "scenes": [s.name for s in self.scenes]}

    def batch(self, rng: np.random.Generator, batch_size: int) -> dict:
        idx = rng.integers(len(self.items), size=batch_size)
        th = rng.uniform(-np.pi, np.pi, batch_size) if self.rotate else np.zeros(batch_size)
        x = self._items(idx)
        if self.rotate:
            x = self._rotate(x, th)
        c, s = np.cos(th), np.sin(th)
        pts = np.empty((batch_size, self.n_points, self.feats[0].shape[1]), np.float32)
        for b in range(batch_size):
            f = self.feats[self.items[idx[b], 0]]
            p = f[rng.choice(len(f), self.n_points, replace=False)]
            px, py = p[:, 0].copy(), p[:, 1].copy()
            p[:, 0], p[:, 1] = c[b] * px - s[b] * py, s[b] * px + c[b] * py
            pts[b] = p
        out = {"x": self.normalize(x).astype(np.float32), "points": pts}
        if self.observation:
            mask = np.zeros(out["x"].shape, bool)
            mask[:, 0] = True
            out["obs_values"] = np.where(mask, out["x"], 0.0).astype(np.float32)
            out["obs_mask"] = mask
        return out
