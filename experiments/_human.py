"""Evaluation and report pieces shared by the human experiments (``pose_scenes``, ``motion_scenes``)."""

from __future__ import annotations

import numpy as np

SETTINGS = ("without_guidance", "with_guidance")


def checkpoint_bounds(loaded) -> tuple[np.ndarray, np.ndarray]:
    """The (27,) normalisation bounds ``xmin``, ``xmax`` (float32) saved in the checkpoint's data metadata."""
    meta = loaded.meta or {}
    if "xmin" not in meta:
        raise ValueError("checkpoint metadata has no normalisation bounds (xmin/xmax); retrain with this experiment")
    return np.asarray(meta["xmin"], np.float32), np.asarray(meta["xmax"], np.float32)


def mean_rows(rows: list[dict]) -> dict:
    """Key-wise mean of metric dicts that share the first one's keys."""
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def aggregate_settings(cases: list[dict], timing: dict) -> dict:
    """``{setting: mean over cases of case[setting], plus body "builtin" and the setting's sampling seconds}``."""
    out = {}
    for name in SETTINGS:
        agg = mean_rows([c[name] for c in cases])
        agg["body"] = "builtin"
        agg["sample_s"] = timing[name]
        out[name] = agg
    return out


def metric_rows(rec: dict, keys) -> list[str]:
    """Markdown rows ``| metric | without | with | test data |`` of the ``keys`` present in the record."""
    lines = []
    for k in keys:
        a, b = rec.get("without_guidance", {}).get(k), rec.get("with_guidance", {}).get(k)
        c = rec.get("test_data", {}).get(k)
        if a is None:
            continue
        lines.append(f"| {k} | {a:.4g} | {b:.4g} | {'' if c is None else f'{c:.4g}'} |")
    return lines


def print_metrics(rec: dict, keys) -> None:
    """Print the without / with guidance columns of ``keys``."""
    print(f"{'metric':<22}{'w/o guidance':>14}{'w/ guidance':>14}")
    for k in keys:
        a, b = rec.get("without_guidance", {}).get(k), rec.get("with_guidance", {}).get(k)
        if a is not None:
            print(f"{k:<22}{a:>14.4g}{b:>14.4g}")
