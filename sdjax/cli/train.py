"""sdjax-train: train a named experiment (``sdjax-train --exp toy2d --preset demo``)."""

from __future__ import annotations

import sys

from sdjax.cli import _common


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    parser, mod = _common.experiment_parser(
        "sdjax-train",
        "Train a scene-conditioned diffusion model. Checkpoints (orbax, whole model + optimizer) and metrics.jsonl "
        "go to --out (default runs/<exp>). Any config field can be overridden, e.g. --train.steps 500.",
        argv,
    )
    parser.add_argument("--out", default=None, help="output directory (default: runs/<experiment>)")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    parser.add_argument("--no-progress", action="store_true", help="disable the progress bar")
    parser.add_argument("--init-from", default=None, metavar="CKPT_DIR",
                        help="fine-tune: start from the weights of this checkpoint folder (its moving average where it "
                             "has one; a sampling-only export works) with a fresh optimizer at step 0. Its network, "
                             "diffusion settings and data normalisation are kept; --model.* / --diffusion.* are "
                             "ignored. With --resume and a checkpoint in --out, training continues from that instead")
    args = parser.parse_args(argv)
    cfg = _common.resolve_config(args, "sdjax-train")
    from sdjax import train as train_lib

    init = None
    if args.init_from:
        try:
            cfg, init = train_lib.fine_tune_start(args.init_from, cfg)
        except (ValueError, FileNotFoundError) as e:
            sys.exit(f"sdjax-train: --init-from: {e}")
    data = mod.train_data(cfg)
    if init is not None and init.meta.get("normalizer"):
        if not hasattr(data, "with_normalizer"):
            sys.exit(f"sdjax-train: --init-from: {cfg.name} data cannot take the checkpoint's normalisation")
        data = data.with_normalizer(init.meta["normalizer"])  # the weights were trained on the checkpoint's scale
    try:
        res = train_lib.train(cfg, data, out_dir=args.out, resume=args.resume, progress=not args.no_progress,
                              init=init)
    except (FileExistsError, ValueError) as e:
        sys.exit(f"sdjax-train: {e}")
    last = res.history[-1] if res.history else {}
    print(f"trained {cfg.name} to step {int(res.state.step)}; final loss {last.get('loss', float('nan')):.4f}; "
          f"checkpoints in {res.out_dir / 'checkpoints'}")


if __name__ == "__main__":
    main()
