"""Shared argument handling for the ``sdjax-*`` commands."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from sdjax import config as config_lib


def pre_parse_experiment(argv: Sequence[str]) -> str | None:
    """Find ``--exp NAME`` before the full parser exists (its config fields become flags)."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--exp")
    known, _ = pre.parse_known_args(argv)
    return known.exp


def experiment_parser(prog: str, description: str, argv: Sequence[str], *, need_exp: bool = True):
    import experiments

    exp = pre_parse_experiment(argv)
    template = None
    mod = None
    if exp is not None:
        try:
            mod = experiments.get(exp)
        except ValueError as e:
            sys.exit(f"{prog}: {e}")
        template = mod.CONFIG
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--exp", required=need_exp, help=f"experiment name, one of: {', '.join(experiments.names())}")
    parser.add_argument("--preset", default=None, help="a named override set of the experiment (e.g. demo, tiny)")
    config_lib.add_config_arguments(parser, template)
    for flag, key in (getattr(mod, "CLI_ALIASES", {}) or {}).items():  # short spellings of config-field flags
        parser.add_argument(flag, dest=f"cfg:{key}", default=None, metavar="VALUE", help=f"same as --{key}")
    return parser, mod


def resolve_config(args: argparse.Namespace, prog: str):
    import experiments

    try:
        return experiments.load_config(args.exp, args.preset, config_lib.overrides_from_args(args))
    except ValueError as e:
        sys.exit(f"{prog}: {e}")


def add_weights_argument(parser) -> None:
    """``--weights auto|ema|raw`` of the commands that sample a checkpoint (``sdjax.train.load_checkpoint``)."""
    parser.add_argument("--weights", choices=("auto", "ema", "raw"), default="auto",
                        help="which weights sample: the moving average of the training weights (ema; a checkpoint "
                             "trained with --train.ema_decay > 0), the raw weights (raw), or ema where the checkpoint "
                             "has it, else raw (auto, default)")
