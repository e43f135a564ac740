"""Offscreen figures for reports and the README (matplotlib, Agg; no display, no OpenGL needed).

* :func:`grasp_grid`: grasps on objects, one panel each, hand meshes posed by MuJoCo kinematics, coloured by the
  physics verdict (green pass / red fail / grey unknown).
* :func:`arm_strip`: a planned Franka motion as a strip of frames (arm geometry of `sdjax.robots.franka`).
* :func:`path_topview`: 2-D paths over the scene's top view (point cloud by colour, or a height map).
* :func:`body_poses`: body meshes (poses) in their scene.
* :func:`guidance_sweep`: grasp success against penetration across guidance scales (a 2-D plot).

Every function takes arrays (or a result dict from `sdjax.viz.files.load_result`), returns the matplotlib
``Figure`` and writes ``out_path`` (PNG/PDF by suffix) when given. Units: metres.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from sdjax.viz import assets, mjmesh  # noqa: E402

__all__ = ["grasp_grid", "arm_strip", "path_topview", "body_poses", "guidance_sweep", "PASS_COLOR", "FAIL_COLOR"]

PASS_COLOR = (0.24, 0.75, 0.35)
FAIL_COLOR = (0.85, 0.24, 0.2)
UNKNOWN_COLOR = (0.6, 0.6, 0.65)
OBJECT_COLOR = (0.8, 0.73, 0.6)


def cluster_simplify(v: np.ndarray, f: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering simplification: snap vertices to a grid, merge, drop collapsed faces.

    The cell size starts at 1/100 of the largest extent and doubles until at most ``max_faces`` faces remain.
    Returns (vertices (V', 3), faces (F', 3)); the input is returned unchanged when it is small enough.
    """
    v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
    if len(f) <= max_faces:
        return v, f
    lo = v.min(axis=0)
    cell = float(np.ptp(v, axis=0).max()) / 100.0
    while True:
        key = np.floor((v - lo) / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        nf = inv[f]
        keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
        nf = np.unique(np.sort(nf[keep], axis=1), axis=0) if keep.any() else nf[:0]
        if len(nf) <= max_faces:
            break
        cell *= 1.5
    nv = np.zeros((inv.max() + 1, 3))
    np.add.at(nv, inv, v)
    nv /= np.bincount(inv)[:, None]
    return nv, nf


_LIGHT = np.array([-0.4, -0.5, 0.77]) / np.linalg.norm([-0.4, -0.5, 0.77])


def _add_mesh(ax, v, f, color, max_faces, alpha=1.0):
    """Add a triangle mesh (simplified to ``max_faces``) with two-sided Lambert shading (0.4 + 0.6 |n . light|)."""
    v, f = cluster_simplify(v, f, max_faces)
    tri = np.asarray(v)[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.4 + 0.6 * np.abs(n @ _LIGHT)
    fc = np.concatenate([np.clip(np.asarray(color)[None] * shade[:, None], 0, 1), np.full((len(f), 1), alpha)], 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors="none", axlim_clip=True))


def _equal_box(ax, pts: np.ndarray, pad: float = 0.0):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + pad
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()


def _finish(fig, title: str | None = None):
    """tight_layout, with room for a figure title when given."""
    if title:
        fig.suptitle(title, fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / fig.get_figheight()))
    else:
        fig.tight_layout()


def _save(fig, out_path):
    if out_path is not None:
        os.makedirs(os.path.dirname(os.path.abspath(out_path)) or ".", exist_ok=True)
        fig.savefig(os.fspath(out_path), dpi=110, bbox_inches="tight")
    return fig


def grasp_grid(
    result: dict,
    out_path: str | os.PathLike | None = None,
    *,
    indices: np.ndarray | None = None,
    n: int = 8,
    cols: int = 4,
    hand: str | None = None,
    max_faces: int = 4000,
    elev: float = 20.0,
    azim: float = -60.0,
    title: str | None = None,
):
    """A grid of grasps on their objects.

    Args:
      result: grasps arrays (``qpos`` (G, 33), ``object_name`` (G,), optional ``success`` (G,),
        ``penetration_mm`` (G,)).
      indices: which grasps to draw (default: the first ``n``, one per object first, then the rest).
      cols: panels per row. hand: hand name (default: the file's ``hand`` or "shadowhand").
      max_faces: faces drawn per mesh (vertex-clustering simplification when larger; matplotlib is slow).
      title: a figure title above the panels.
    """
    from sdjax.viz.files import validate

    r = validate(result)
    if str(r["kind"]) != "grasps":
        raise ValueError(f"grasp_grid: expected a grasps result, got kind {r['kind']}")
    names = r["object_name"]
    if indices is None:
        first = [int(np.flatnonzero(names == o)[0]) for o in dict.fromkeys(names.tolist())]
        rest = [i for i in range(len(names)) if i not in first]
        indices = np.array((first + rest)[:n])
    indices = np.asarray(indices, int)
    hg = assets.hand_geometry(hand or (str(r["hand"]) if "hand" in r else "shadowhand"))
    rows = int(np.ceil(len(indices) / cols))
    fig = plt.figure(figsize=(3.0 * min(cols, len(indices)), 3.0 * rows))
    for k, i in enumerate(indices):
        ax = fig.add_subplot(rows, min(cols, len(indices)), k + 1, projection="3d")
        ov, of = assets.object_mesh(str(names[i]))
        t, R, q = assets.split_qpos33(r["qpos"][i])
        hv, hf, _ = mjmesh.posed_mesh(hg.model, hg.model_qpos(q), hg.meshes, root=(t, R))
        if "success" in r:
            col = PASS_COLOR if bool(r["success"][i]) else FAIL_COLOR
        else:
            col = UNKNOWN_COLOR
        _add_mesh(ax, ov, of, OBJECT_COLOR, max_faces)
        _add_mesh(ax, hv, hf, col, max_faces)
        _equal_box(ax, ov, pad=0.06)  # framed on the object: the forearm runs out of the panel
        ax.view_init(elev=elev, azim=azim)
        label = f"{names[i]} #{i}"
        if "penetration_mm" in r:
            label += f"\n{float(r['penetration_mm'][i]):.1f} mm"
        ax.set_title(label, fontsize=8)
    _finish(fig, title)
    return _save(fig, out_path)


def arm_strip(
    qpos: np.ndarray,
    out_path: str | os.PathLike | None = None,
    *,
    frames: int = 5,
    scene_points: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    elev: float = 25.0,
    azim: float = -50.0,
    title: str | None = None,
):
    """One Franka trajectory (T, 7) drawn at ``frames`` evenly spaced times, side by side, over the scene cloud."""
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != 7:
        raise ValueError(f"qpos: expected (T, 7), got {qpos.shape}")
    arm = assets.arm_geometry()
    ts = np.unique(np.linspace(0, len(qpos) - 1, frames).round().astype(int))
    fig = plt.figure(figsize=(3.0 * len(ts), 3.2))
    for k, t in enumerate(ts):
        ax = fig.add_subplot(1, len(ts), k + 1, projection="3d")
        v, f, c = mjmesh.posed_mesh(arm.model, arm.model_qpos(qpos[t]), arm.meshes)
        _add_mesh(ax, v, f, (0.85, 0.85, 0.9), 6000)
        pts = [v]
        if scene_points is not None:
            sp = np.asarray(scene_points)
            ax.scatter(sp[:, 0], sp[:, 1], sp[:, 2], s=0.5, c="0.4", alpha=0.4)
        if goal is not None:
            ax.scatter(*np.asarray(goal)[:3], s=40, c=[FAIL_COLOR])
            pts.append(np.asarray(goal)[None, :3])
        _equal_box(ax, np.concatenate(pts), pad=0.05)
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(f"t = {t}", fontsize=9)
    _finish(fig, title)
    return _save(fig, out_path)


def path_topview(
    paths: np.ndarray,
    out_path: str | os.PathLike | None = None,
    *,
    scene_points: np.ndarray | None = None,
    scene_colors: np.ndarray | None = None,
    height: np.ndarray | None = None,
    height_bounds: tuple[float, float, float, float] | None = None,
    success: np.ndarray | None = None,
    title: str | None = None,
    goals: np.ndarray | None = None,
):
    """Paths (E, T, 2) over the scene's top view: the cloud sorted by z (top surfaces drawn last) or a height map.

    Start: green dot; goal: red star at ``goals`` (E, 2) when given, else at each path's last point. Paths are blue,
    or green / red by ``success`` (E,)."""
    paths = np.asarray(paths, np.float64)
    if paths.ndim == 2:
        paths = paths[None]
    if paths.ndim != 3 or paths.shape[-1] != 2:
        raise ValueError(f"paths: expected (E, T, 2), got {paths.shape}")
    fig, ax = plt.subplots(figsize=(6, 6))
    if height is not None:
        if height_bounds is None:
            raise ValueError("height_bounds (xmin, xmax, ymin, ymax) is needed with height")
        ax.imshow(np.asarray(height), origin="lower", extent=tuple(height_bounds), cmap="Greys")
    if scene_points is not None:
        sp = np.asarray(scene_points)
        floor = sp[:, 2] < np.min(sp[:, 2]) + 0.05
        ax.scatter(sp[floor, 0], sp[floor, 1], s=0.5, c="0.88")  # the floor as a pale background
        order = np.flatnonzero(~floor)[np.argsort(sp[~floor, 2])]
        c = None if scene_colors is None else np.asarray(scene_colors)[order]
        if c is not None and (c.dtype.kind in "ui" or c.max() > 1.0):  # 0-255 colours (uint8 or float)
            c = np.clip(c / 255.0, 0.0, 1.0)
        if c is None:
            ax.scatter(sp[order, 0], sp[order, 1], s=1.0, c=sp[order, 2], cmap="viridis")
        else:
            ax.scatter(sp[order, 0], sp[order, 1], s=1.0, c=c)
    for e, p in enumerate(paths):
        col = "tab:blue" if success is None else ("tab:green" if success[e] else "tab:red")
        ax.plot(p[:, 0], p[:, 1], "-", color=col, lw=2)
        ax.plot(*p[0], "o", color="tab:green", ms=6)
        ax.plot(*(p[-1] if goals is None else np.asarray(goals)[e]), "*", color="tab:red", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, out_path)


def body_poses(
    vertices: np.ndarray,
    faces: np.ndarray,
    out_path: str | os.PathLike | None = None,
    *,
    scene_points: np.ndarray | None = None,
    cols: int = 4,
    max_faces: int = 4000,
    elev: float = 25.0,
    azim: float = -60.0,
    scene_colors: np.ndarray | None = None,
    titles: list[str] | None = None,
    title: str | None = None,
):
    """Body meshes (E, V, 3) with shared faces (F, 3), one panel each, over an optional scene cloud (N, 3) coloured
    by ``scene_colors`` (N, 3), 0-255 or 0-1, else grey. A list of E clouds (and colours) gives each panel its own
    (e.g. the room cropped around each body). ``titles``: one per panel; ``title``: above the figure."""
    vertices = np.asarray(vertices, np.float64)
    if vertices.ndim == 2:
        vertices = vertices[None]
    if vertices.ndim != 3 or vertices.shape[-1] != 3:
        raise ValueError(f"vertices: expected (E, V, 3), got {vertices.shape}")
    n = len(vertices)
    c = min(cols, n)
    rows = int(np.ceil(n / c))
    fig = plt.figure(figsize=(3.2 * c, 3.2 * rows))
    for e in range(n):
        ax = fig.add_subplot(rows, c, e + 1, projection="3d")
        _add_mesh(ax, vertices[e], faces, (0.6, 0.67, 0.9), max_faces)
        pts = [vertices[e]]
        if scene_points is not None:
            per_panel = isinstance(scene_points, (list, tuple))
            sp = np.asarray(scene_points[e] if per_panel else scene_points)
            pc = "0.5"
            if scene_colors is not None:
                pc = np.asarray(scene_colors[e] if per_panel else scene_colors, np.float64)
                pc = np.clip(pc / 255.0 if pc.max() > 1.0 else pc, 0.0, 1.0)
            ax.scatter(sp[:, 0], sp[:, 1], sp[:, 2], s=0.6, c=pc, alpha=0.5)
            pts.append(sp)
        _equal_box(ax, np.concatenate(pts))
        ax.view_init(elev=elev, azim=azim)
        if titles is not None:
            ax.set_title(titles[e], fontsize=8)
    _finish(fig, title)
    return _save(fig, out_path)


def guidance_sweep(
    record: dict,
    out_path: str | os.PathLike | None = None,
    *,
    reference: list[tuple[float, float, float]] | None = None,
    reference_label: str = "SceneDiffuser (Table A3)",
    title: str | None = None,
):
    """Success against penetration across guidance scales, one line per physics protocol, each point labelled by
    its lambda.

    Args:
      record: a ``sdjax-eval --exp grasp_multidex`` results record: ``sweep`` = [{"label", "lambda"}] and, per
        protocol, ``record[protocol][label]`` with ``success_all`` (fraction), ``penetration_mm`` (mean over
        successful grasps, the paper's metric) and ``mean_penetration_all_mm`` (the mean over all grasps of the max
        signed depth).
      reference: optional (lambda, success %, penetration mm) points drawn in grey on the left panel.
    Left panel: the paper's penetration (successful grasps only); right: the mean signed depth over every grasp, which
    shows the guidance's effect even when few grasps pass. Units: %, mm.
    """
    sweep = record.get("sweep") or [{"label": "without_guidance", "lambda": 0.0},
                                    {"label": "with_guidance", "lambda": record.get("guidance_scale", 0.0)}]
    protos = [p for p in ("scenediffuser", "strict") if p in record]
    if not protos:
        raise ValueError("guidance_sweep: the record has no protocol results (scenediffuser / strict)")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    keys = (("penetration_mm", "penetration of successful grasps (mm)"),
            ("mean_penetration_all_mm", "mean max signed depth, all grasps (mm)"))
    for ax, (key, xlabel) in zip(axes, keys):
        for proto, marker in zip(protos, "os"):
            pts = []
            for row in sweep:
                m = record[proto].get(row["label"])
                if m is not None and np.isfinite(m.get(key, np.nan)):
                    pts.append((row["lambda"], m[key], 100.0 * m["success_all"]))
            if not pts:
                continue
            lam, x, y = map(np.asarray, zip(*pts))
            ax.plot(x, y, marker=marker, label=f"sdjax, protocol {proto}")
            for li, xi, yi in zip(lam, x, y):
                ax.annotate(f"\u03bb={li:g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=8)
        if reference and key == "penetration_mm":
            lam, y, x = map(np.asarray, zip(*reference))
            ax.plot(x, y, marker="^", color="0.55", ls="--", label=reference_label)
            for li, xi, yi in zip(lam, x, y):
                ax.annotate(f"\u03bb={li:g}", (xi, yi), textcoords="offset points", xytext=(4, -10), fontsize=7,
                            color="0.45")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success, all grasps (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    _finish(fig, title)
    return _save(fig, out_path)
