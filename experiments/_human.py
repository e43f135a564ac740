"""Pieces shared by the human experiments (``pose_scenes``, ``motion_scenes``): the SMPL-X / PROX route (config
checks, body, scenes, training data) and the evaluation and report helpers.

Route. Both experiments use the built-in body in procedural rooms by default; with ``data.smplx_dir`` and
``data.prox_dir`` (CLI ``--smplx-dir DIR --prox-dir DIR``) they use SMPL-X (79-D poses) in the PROX scenes with the
LEMO fits (``data.lemo_dir``, default the PROX folder) of ``data.train_scenes`` / ``data.test_scenes``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sdjax.data.prox import PROX_TEST_SCENES, PROX_TRAIN_SCENES

SETTINGS = ("without_guidance", "with_guidance")


@dataclasses.dataclass(frozen=True)
class ProxRoute:
    """Data settings of the SMPL-X / PROX route, shared by ``PoseData`` and ``MotionData``.

    Attributes:
      smplx_dir, prox_dir: the SMPL-X / PROX route (both or neither; ``--smplx-dir`` / ``--prox-dir``).
      lemo_dir: the LEMO fits' folder (empty = prox_dir). gender: SMPL-X model file (neutral / male / female).
      train_scenes, test_scenes: PROX scenes of each split. frame_interval: keep every n-th LEMO frame.
    """

    smplx_dir: str = ""
    prox_dir: str = ""
    lemo_dir: str = ""
    gender: str = "neutral"
    train_scenes: tuple = PROX_TRAIN_SCENES
    test_scenes: tuple = PROX_TEST_SCENES
    frame_interval: int = 1

# CLI short forms of config fields (sdjax.cli._common adds them next to the --data.* flags)
CLI_ALIASES = {"--smplx-dir": "data.smplx_dir", "--prox-dir": "data.prox_dir", "--lemo-dir": "data.lemo_dir"}
SMPLX_DIM = 79


def uses_smplx(cfg) -> bool:
    """True when the config selects the SMPL-X / PROX route (``data.smplx_dir`` and ``data.prox_dir`` set)."""
    return bool(cfg.data.smplx_dir or cfg.data.prox_dir)


def check_smplx_route(cfg) -> None:
    """Fail early on a half-given or incomplete SMPL-X / PROX route.

    Raises:
      ValueError: only one of ``data.smplx_dir`` / ``data.prox_dir`` given, no SMPL-X model file of
        ``data.gender``, files of the PROX layout or LEMO fits missing for the configured scenes, or a model width
        other than 79 (the message lists what was expected and where).
    """
    import os

    d = cfg.data
    if not uses_smplx(cfg):
        if getattr(d, "lemo_dir", ""):
            raise ValueError(f"{cfg.name}: --lemo-dir belongs to the SMPL-X route; give --smplx-dir and --prox-dir "
                             "too, or leave it out for the built-in body")
        return
    if not (d.smplx_dir and d.prox_dir):
        given, other = ("--smplx-dir", "--prox-dir") if d.smplx_dir else ("--prox-dir", "--smplx-dir")
        raise ValueError(f"{cfg.name}: {given} was given without {other}; the SMPL-X route needs both "
                         "(--smplx-dir: the folder holding SMPLX_NEUTRAL.npz / SMPLX_MALE.npz / SMPLX_FEMALE.npz; "
                         "--prox-dir: the PROX folder with scenes/, cam2world/, sdf/, body_segments/ and the LEMO "
                         "fits), or neither for the built-in body")
    from sdjax.bodies.smplx import smplx_model_path
    from sdjax.data.prox_scenes import PROX_LAYOUT, prox_layout_problems

    if not os.path.isdir(d.smplx_dir) and not os.path.isfile(d.smplx_dir):
        raise ValueError(f"{cfg.name}: --smplx-dir {d.smplx_dir}: no such folder (expected the folder holding "
                         f"SMPLX_{d.gender.upper()}.npz or .pkl)")
    try:
        smplx_model_path(d.smplx_dir, d.gender)
    except (FileNotFoundError, ValueError) as e:
        raise ValueError(f"{cfg.name}: --smplx-dir: {e}") from None
    scenes = tuple(d.train_scenes) + tuple(d.test_scenes)
    problems = prox_layout_problems(d.prox_dir, scenes, d.lemo_dir or None)
    if problems:
        more = f" (and {len(problems) - 12} more)" if len(problems) > 12 else ""
        raise ValueError(f"{cfg.name}: --prox-dir {d.prox_dir} lacks files for scenes {list(scenes)}: "
                         + "; ".join(problems[:12]) + more + f". Expected {PROX_LAYOUT}; choose other scenes with "
                         "--data.train_scenes A,B --data.test_scenes C")
    if cfg.model.d_x != SMPLX_DIM:
        raise ValueError(f"{cfg.name}: the SMPL-X route needs model.d_x = {SMPLX_DIM}, got {cfg.model.d_x}")


def finalize_config(cfg):
    """The config the experiment runs: with the SMPL-X route, ``model.d_x`` becomes 79 and the route is checked
    (:func:`check_smplx_route`); otherwise unchanged."""
    if not uses_smplx(cfg):
        check_smplx_route(cfg)
        return cfg
    if cfg.model.d_x == 27:
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, d_x=SMPLX_DIM))
    check_smplx_route(cfg)
    return cfg


def smplx_body(cfg, _cache: dict = {}):  # noqa: B006 (one loaded body per folder and gender)
    """The SMPL-X body of ``data.smplx_dir`` / ``data.gender`` with PROX's contact parts (``body_segments/``)."""
    import os

    from sdjax.bodies.smplx_body import load_smplx_body
    from sdjax.data.prox import load_body_segments

    d = cfg.data
    key = (d.smplx_dir, d.gender, d.prox_dir)
    if key not in _cache:
        _cache.clear()
        seg = load_body_segments(os.path.join(d.prox_dir, "body_segments"))
        _cache[key] = load_smplx_body(d.smplx_dir, seg, d.gender)
    return _cache[key]


def route_body(cfg):
    """The experiment's body: SMPL-X on the PROX route, else the built-in body."""
    if uses_smplx(cfg):
        return smplx_body(cfg)
    from sdjax.bodies.builtin import load_builtin_body

    return load_builtin_body()


def prox_scenes(cfg, split: str, *, horizon: int = 1, min_travel: float = 0.0, n_refs: int = 0) -> list:
    """The PROX scenes of ``split`` ('train' / 'test') with their LEMO frames (the test split with SDF grids and
    ``n_refs`` reference items)."""
    from sdjax.tasks.human.prox_data import load_prox_scene

    d = cfg.data
    names = d.train_scenes if split == "train" else d.test_scenes
    body = smplx_body(cfg)
    return [load_prox_scene(d.prox_dir, s, body, lemo_dir=d.lemo_dir or None, n_points=d.scene_points,
                            seed=d.seed + k, frame_interval=d.frame_interval, with_sdf=split == "test",
                            horizon=horizon, min_travel=min_travel, n_refs=n_refs if split == "test" else 0)
            for k, s in enumerate(names)]


def prox_train_data(cfg, *, horizon: int = 1, stride: int = 1, min_travel: float = 0.0, observation: bool = False):
    """:class:`sdjax.tasks.human.prox_data.ProxTrainData` over the training scenes."""
    from sdjax.tasks.human.prox_data import ProxTrainData

    check_smplx_route(cfg)
    return ProxTrainData(prox_scenes(cfg, "train"), smplx_body(cfg), n_points=cfg.model.n_points, horizon=horizon,
                         stride=stride, min_travel=min_travel, rotate=cfg.data.rotate, use_color=cfg.data.use_color,
                         observation=observation)


def eval_sdf(cfg, room):
    """A test room's SDF: the PROX grid of a scene, else the procedural room's box-union grid."""
    if getattr(room, "sdf", None) is not None:
        return room.sdf
    from sdjax.tasks.human.pose import room_sdf

    return room_sdf(room, cfg.data.sdf_dim)


def checkpoint_bounds(loaded) -> tuple[np.ndarray, np.ndarray]:
    """The (D,) normalisation bounds ``xmin``, ``xmax`` (float32; D = 27 built-in, 79 SMPL-X) saved in the
    checkpoint's data metadata."""
    meta = loaded.meta or {}
    if "xmin" not in meta:
        raise ValueError("checkpoint metadata has no normalisation bounds (xmin/xmax); retrain with this experiment")
    return np.asarray(meta["xmin"], np.float32), np.asarray(meta["xmax"], np.float32)


def mean_rows(rows: list[dict]) -> dict:
    """Key-wise mean of metric dicts that share the first one's keys."""
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def aggregate_settings(cases: list[dict], timing: dict, body: str = "builtin") -> dict:
    """``{setting: mean over cases of case[setting], plus the body's name and the setting's sampling seconds}``."""
    out = {}
    for name in SETTINGS:
        agg = mean_rows([c[name] for c in cases])
        agg["body"] = body
        agg["sample_s"] = timing[name]
        out[name] = agg
    return out


def add_guide_step_arguments(parser) -> None:
    """``--guide-units`` and ``--guide-mode``: how the pose / motion guidance step is taken (defaults: the paper's)."""
    parser.add_argument("--guide-units", choices=("normalised", "physical"), default="normalised",
                        help="where the guidance gradient is clipped and scaled: 'normalised' (the paper: per "
                             "min-max unit, up to ~1.1 m of translation per step with room-wide bounds) or "
                             "'physical' (metres and radians, mapped back; an sdjax option: with div_var, --scale 0.5 "
                             "and --contact-weight 0.15 each step moves at most 5 cm / 0.05 rad, the setting of "
                             "docs/results/pose_scenes.json)")
    parser.add_argument("--guide-mode", choices=("div_var", "normal"), default="div_var",
                        help="'div_var' (the paper: no variance factor) or 'normal' (times the posterior variance, "
                             "so the step anneals; use a lambda near 1000; it vanishes at the last steps, where "
                             "beta~_t is about 0)")
    parser.add_argument("--guide-joint-bounds", action="store_true",
                        help="keep the guided joint angles inside the training data's range (an sdjax option)")


def guide_step_settings(args) -> dict:
    """The ``mode`` / ``units`` / ``joint_bounds`` sampler keywords of :func:`add_guide_step_arguments` options."""
    return {"mode": getattr(args, "guide_mode", "div_var"), "units": getattr(args, "guide_units", "normalised"),
            "joint_bounds": bool(getattr(args, "guide_joint_bounds", False))}


def guide_step_record(args) -> dict:
    """The results-record fields ``guide_mode``, ``guide_units``, ``guide_joint_bounds`` of the same options."""
    return {f"guide_{k}": v for k, v in guide_step_settings(args).items()}


def fmt_metric(key: str, value: float) -> str:
    """A metric for a table: the saturated non-collision scores to 6 decimals (0.9999 hides their changes)."""
    return f"{value:.6f}" if key.startswith("non_collision") else f"{value:.4g}"


def metric_rows(rec: dict, keys) -> list[str]:
    """Markdown rows ``| metric | without | with | test data |`` of the ``keys`` present in the record."""
    lines = []
    for k in keys:
        a, b = rec.get("without_guidance", {}).get(k), rec.get("with_guidance", {}).get(k)
        c = rec.get("test_data", {}).get(k)
        if a is None:
            continue
        lines.append(f"| {k} | {fmt_metric(k, a)} | {fmt_metric(k, b)} | {'' if c is None else fmt_metric(k, c)} |")
    return lines


def print_metrics(rec: dict, keys) -> None:
    """Print the without / with guidance columns of ``keys``."""
    print(f"{'metric':<22}{'w/o guidance':>14}{'w/ guidance':>14}")
    for k in keys:
        a, b = rec.get("without_guidance", {}).get(k), rec.get("with_guidance", {}).get(k)
        if a is not None:
            print(f"{k:<22}{a:>14.4g}{b:>14.4g}")
