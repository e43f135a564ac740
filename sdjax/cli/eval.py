"""sdjax-eval: evaluate a trained experiment (``--exp NAME --ckpt DIR``) or a grasps file (``grasp ...``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sdjax.cli import _common


def _eval_grasp_file(argv) -> None:
    from sdjax.cli import eval_grasp

    parser = argparse.ArgumentParser(
        prog="sdjax-eval grasp",
        description="Physics-test a grasps file (npz with qpos (G,33) + object_name, or res_diffuser.pkl) in MuJoCo.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    eval_grasp.add_arguments(parser)
    eval_grasp.run(parser.parse_args(argv))


def _public(result: dict) -> dict:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def write_figures(mod, cfg, res: dict, out_dir) -> list[Path]:
    """The experiment module's ``figures(cfg, res, out_dir)`` (PNG paths); a warning when it has none."""
    if not hasattr(mod, "figures"):
        print(f"sdjax-eval: experiment {cfg.name!r} has no figures; --figures ignored", file=sys.stderr)
        return []
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return [Path(p) for p in mod.figures(cfg, res, Path(out_dir))]


def with_data_overrides(mod, loaded, args):
    """The checkpoint with the ``data.*`` fields given on the command line (e.g. ``--prox-dir`` on another machine)
    applied to its config and the experiment's ``finalize_config`` checks run; the model fields stay the
    checkpoint's (a data setting that needs another model exits with a message)."""
    import dataclasses

    from sdjax import config as config_lib

    over = {k: v for k, v in config_lib.overrides_from_args(args).items() if k.startswith("data.")}
    if not over and not hasattr(mod, "finalize_config"):
        return loaded
    try:
        cfg = config_lib.replace(loaded.cfg, over)
        if hasattr(mod, "finalize_config"):
            cfg = mod.finalize_config(cfg)
    except ValueError as e:
        sys.exit(f"sdjax-eval: {e}")
    if cfg.model != loaded.cfg.model:
        sys.exit(f"sdjax-eval: checkpoint {args.ckpt} has a model with d_x={loaded.cfg.model.d_x}, but these data "
                 f"settings need d_x={cfg.model.d_x}; evaluate a checkpoint trained with the same data flags")
    return dataclasses.replace(loaded, cfg=cfg, trained_data=loaded.trained_data or loaded.cfg.data)


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "grasp":
        return _eval_grasp_file(argv[1:])
    parser, mod = _common.experiment_parser(
        "sdjax-eval",
        "Evaluate a trained experiment: sample on its unseen test set (with and without guidance) and score it. "
        "Use `sdjax-eval grasp --help` to physics-test a grasps file instead.",
        argv,
    )
    parser.add_argument("--ckpt", required=True, help="training output directory holding checkpoints/")
    _common.add_weights_argument(parser)
    parser.add_argument("--out", default=None, help="where to write eval.json (default: <ckpt>/eval.json)")
    parser.add_argument("--figures", action="store_true",
                        help="also write the experiment's figures (PNG) next to eval.json: grasps on the unseen "
                             "objects, arm frame strips, paths over the scene's top view, bodies in the rooms")
    if mod is not None and hasattr(mod, "add_eval_arguments"):
        mod.add_eval_arguments(parser)
    args = parser.parse_args(argv)
    from sdjax import results, train

    try:
        loaded = train.load_checkpoint(args.ckpt, weights=args.weights)
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"sdjax-eval: {e}")
    if loaded.cfg.name != args.exp:
        sys.exit(f"sdjax-eval: checkpoint {args.ckpt} was trained for experiment {loaded.cfg.name!r}, not {args.exp!r}")
    loaded = with_data_overrides(mod, loaded, args)
    out = Path(args.out) if args.out else Path(args.ckpt) / "eval.json"

    def on_partial(res: dict) -> None:
        """Write the record so far, marked ``"partial": true`` (an experiment calls it between its long stages, so
        a run cut off later keeps what it measured); the final write replaces it."""
        results.write_json(out, results.stamp({"experiment": args.exp, "checkpoint": str(args.ckpt),
                                               "step": loaded.step, "weights": loaded.weights, **_public(res),
                                               "partial": True}))

    args.on_partial = on_partial
    res = mod.evaluate(loaded.cfg, loaded, args)
    figs = write_figures(mod, loaded.cfg, res, out.parent) if args.figures else []
    rec = results.stamp({"experiment": args.exp, "checkpoint": str(args.ckpt), "step": loaded.step,
                         "weights": loaded.weights, **_public(res)})
    if figs:
        rec["figures"] = [str(f) for f in figs]
    results.write_json(out, rec)
    if hasattr(mod, "print_table"):
        mod.print_table(rec)
    else:
        print(json.dumps(_public(res), indent=2, default=str))
    for f in figs:
        print(f"wrote {f}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
