"""sdjax-sample: draw samples from a trained experiment and write them to a file other commands read."""

from __future__ import annotations

import sys

from sdjax.cli import _common


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    parser, mod = _common.experiment_parser(
        "sdjax-sample",
        "Sample from a trained model (optionally with guidance) and write the samples to --out. "
        "Each experiment adds its own options (see --exp NAME --help).",
        argv,
    )
    parser.add_argument("--ckpt", required=True, help="training output directory holding checkpoints/")
    _common.add_weights_argument(parser)
    parser.add_argument("--out", required=False, default=None, help="output file (default: <ckpt>/samples.npz)")
    if mod is not None and hasattr(mod, "add_sample_arguments"):
        mod.add_sample_arguments(parser)
    args = parser.parse_args(argv)
    if not hasattr(mod, "sample"):
        sys.exit(f"sdjax-sample: experiment {args.exp!r} has no sample(); use sdjax-eval instead")
    from sdjax import train

    try:
        loaded = train.load_checkpoint(args.ckpt, weights=args.weights)
    except (FileNotFoundError, ValueError) as e:
        sys.exit(f"sdjax-sample: {e}")
    path = mod.sample(loaded.cfg, loaded, args)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
