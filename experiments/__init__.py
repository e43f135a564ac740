"""Named experiments. Each is a module ``experiments/<name>.py`` that defines

* ``CONFIG``: a frozen :class:`sdjax.config.ExperimentConfig`;
* ``PRESETS`` (optional): ``{preset_name: {"train.steps": ..., ...}}`` override sets (``--preset demo``);
* ``train_data(cfg) -> TrainData``: an object with ``batch(rng, batch_size) -> dict`` of numpy arrays
  (``x`` (B, L, D) normalised, ``points`` (B, N, C), optional ``obs_values``/``obs_mask`` (B, L, D));
* ``evaluate(cfg, model, args) -> dict`` and optionally ``sample(cfg, model, args)``,
  ``add_eval_arguments(parser)`` / ``add_sample_arguments(parser)``;
* ``finalize_config(cfg) -> cfg`` (optional): checks and derived fields applied after every override;
* ``CLI_ALIASES`` (optional): ``{"--short-flag": "group.field"}``, extra spellings of config-field flags.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType
from typing import Any

from sdjax import config as _config


def names() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def get(name: str) -> ModuleType:
    """Import ``experiments.<name>``; unknown names raise ValueError listing the known ones."""
    known = names()
    if name not in known:
        raise ValueError(f"unknown experiment {name!r}; known experiments: {', '.join(known)}")
    return importlib.import_module(f"experiments.{name}")


def load_config(name: str, preset: str | None = None, overrides: dict[str, Any] | None = None):
    """The experiment's CONFIG, with a preset's overrides and then the user's overrides applied."""
    mod = get(name)
    cfg = mod.CONFIG
    if preset:
        presets = getattr(mod, "PRESETS", {})
        if preset not in presets:
            raise ValueError(f"experiment {name!r} has no preset {preset!r}; presets: {', '.join(presets) or 'none'}")
        cfg = _config.replace(cfg, presets[preset])
    cfg = _config.replace(cfg, overrides or {})
    return mod.finalize_config(cfg) if hasattr(mod, "finalize_config") else cfg
