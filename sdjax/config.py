"""Experiment configuration: frozen dataclasses, with every field overridable from the command line.

An experiment is ``ExperimentConfig(name, task, diffusion, model, train, data)``. Each nested field can be set as
``--diffusion.steps 30`` or ``--set train.lr=3e-4`` on any ``sdjax-*`` command (see :func:`add_config_arguments`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from typing import Any


@dataclasses.dataclass(frozen=True)
class DiffusionConfig:
    """DDPM settings (reference section 2)."""

    steps: int = 100  # T
    schedule: str = "linear"  # linear | cosine | sqrt
    beta_start: float = 1e-4
    beta_end: float = 1e-2
    loss: str = "l2"  # l1 | l2
    t_sampling: str = "half"  # half (antithetic t, T-1-t) | all


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """eps-network + scene encoder (reference section 3). Defaults are the original sizes."""

    d_x: int = 27
    horizon: int = 1  # L, number of tokens of x
    encoder: str = "pointnet2"  # pointnet | pointnet2 | pointtransformer
    attention: str = "cross"  # cross | self
    use_position_embedding: bool = False
    c_in: int = 3  # point channels (3 xyz, 6 xyz+rgb)
    n_points: int = 2048
    d_model: int = 512
    nblocks: int = 4
    num_heads: int = 8
    dim_head: int = 64
    encoder_width: float = 1.0  # multiplies the scene encoder's widths (1.0 = reference)
    num_tokens: int = 8  # PointNet token count
    dropout: float = 0.1


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The generic training loop (``sdjax.train``)."""

    steps: int = 1000
    batch_size: int = 128
    lr: float = 1e-4
    seed: int = 0
    log_every: int = 50
    ckpt_every: int = 500
    keep_checkpoints: int = 2
    out_dir: str = ""  # default runs/<experiment name>
    grad_clip: float = 0.0  # 0 = off (the original has none)
    time_limit_s: float = 0.0  # stop (and checkpoint) after this much wall time; 0 = off
    # host threads that build the next batches while the device trains (batch i depends only on (seed, i), so the
    # result is the same for any count); 0 = build each batch in the loop, where the device waits for it. A grasp
    # batch (each object cloud subsampled and rotated) is about 9 ms of NumPy on one core (evals/bench_train_input.py).
    # The first H100 call with 4 threads trained the grasp `cpu` preset at 16,746 samples/s (median; 99,210 steps in
    # 450 s) against 2,113-3,671 in the calls before (docs/performance.md, "Training input").
    data_workers: int = 4
    # exponential moving average of the weights, sampled from instead of the raw weights; 0 = off (the original has
    # none). Per step the decay is min(ema_decay, (1 + step) / (10 + step)), so early averages forget the init.
    ema_decay: float = 0.0


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    name: str
    task: str
    diffusion: DiffusionConfig = DiffusionConfig()
    model: ModelConfig = ModelConfig()
    train: TrainConfig = TrainConfig()
    data: Any = None  # a task-specific frozen dataclass

    @property
    def out_dir(self) -> str:
        return self.train.out_dir or f"runs/{self.name}"


def to_dict(cfg: Any) -> Any:
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    return cfg


def flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """{"train.steps": 1000, ...} for every leaf field."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _field_type(cfg: Any, name: str) -> Any:
    hints = typing.get_type_hints(type(cfg))
    return hints.get(name, type(getattr(cfg, name)))


def _coerce(value: Any, current: Any, typ: Any, key: str) -> Any:
    if not isinstance(value, str):
        return value
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value.lower() in ("none", "null"):
            return None
        typ = args[0] if args else str
    if typ is bool or isinstance(current, bool):
        if value.lower() in ("1", "true", "yes", "on"):
            return True
        if value.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{key}: expected a boolean (true/false), got {value!r}")
    if typ is int or (isinstance(current, int) and typ is not float):
        try:
            return int(value)
        except ValueError:
            raise ValueError(f"{key}: expected an integer, got {value!r}") from None
    if typ is float or isinstance(current, float):
        try:
            return float(value)
        except ValueError:
            raise ValueError(f"{key}: expected a number, got {value!r}") from None
    if isinstance(current, tuple) or typing.get_origin(typ) is tuple:
        parsed = json.loads(value) if value.startswith("[") else [v for v in value.split(",") if v]
        return tuple(parsed)
    return value


def replace(cfg: Any, overrides: dict[str, Any], _prefix: str = "") -> Any:
    """Return a copy of ``cfg`` with dotted-key overrides applied ("model.d_model": 64)."""
    if not overrides:
        return cfg
    grouped: dict[str, dict[str, Any]] = {}
    direct: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(cfg)}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if head not in names:
            raise ValueError(
                f"unknown config field {_prefix + key!r} for {type(cfg).__name__}; known fields: "
                f"{', '.join(sorted(names))}"
            )
        if rest:
            grouped.setdefault(head, {})[rest] = value
        else:
            current = getattr(cfg, head)
            if dataclasses.is_dataclass(current) and isinstance(value, dict):
                grouped.setdefault(head, {}).update(value)
            else:
                direct[head] = _coerce(value, current, _field_type(cfg, head), _prefix + key)
    for head, sub in grouped.items():
        current = getattr(cfg, head)
        if not dataclasses.is_dataclass(current):
            raise ValueError(f"config field {head!r} is not a group; cannot set {list(sub)}")
        direct[head] = replace(current, sub, f"{_prefix}{head}.")
    return dataclasses.replace(cfg, **direct)


def from_dict(template: Any, d: dict[str, Any]) -> Any:
    """Rebuild a config from :func:`to_dict` output, using ``template`` for the types."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, v: Any, t: Any) -> None:
        if dataclasses.is_dataclass(t) and isinstance(v, dict):
            for k, vv in v.items():
                walk(f"{prefix}{k}.", vv, getattr(t, k, None))
        else:
            flat[prefix[:-1]] = tuple(v) if isinstance(v, list) else v

    walk("", d, template)
    return replace(template, flat)


def add_config_arguments(parser: argparse.ArgumentParser, template: ExperimentConfig | None = None) -> None:
    """Add ``--set key=value`` (repeatable) and, when a template is given, one ``--group.field`` flag per field."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any config field, e.g. --set train.steps=200 --set model.encoder=pointnet (repeatable)",
    )
    if template is not None:
        group = parser.add_argument_group("config fields (each overrides the experiment's default)")
        for key, value in flatten(template).items():
            if key in ("name", "task"):
                continue
            group.add_argument(f"--{key}", dest=f"cfg:{key}", default=None, metavar=type(value).__name__.upper(),
                               help=f"default: {value!r}")


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in getattr(args, "set", []) or []:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    for k, v in vars(args).items():
        if k.startswith("cfg:") and v is not None:
            out[k[4:]] = v
    return out
