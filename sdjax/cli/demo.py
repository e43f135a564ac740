"""``make demo``: train the default experiment on its built-in data, then evaluate it and write a figure."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="sdjax-demo", description=__doc__)
    p.add_argument("--exp", default="toy2d", help="experiment to run")
    p.add_argument("--preset", default="demo", help="preset of that experiment")
    p.add_argument("--out", default=None, help="output directory (default runs/<exp>-demo)")
    p.add_argument("--fresh", action="store_true", help="delete an earlier demo run first")
    args = p.parse_args(argv)
    out = Path(args.out or f"runs/{args.exp}-demo")
    if args.fresh and out.exists():
        shutil.rmtree(out)
    from sdjax.cli import eval as eval_cli
    from sdjax.cli import train as train_cli

    print(f"== training {args.exp} (preset {args.preset}) into {out}")
    train_cli.main(["--exp", args.exp, "--preset", args.preset, "--out", str(out), "--resume"])
    print(f"== evaluating {out}")
    eval_cli.main(["--exp", args.exp, "--ckpt", str(out), "--figures"])
    print(f"== done: results in {out}/eval.json, figures in {out}/")
    viewer_files = sorted(out.glob("*.npz"))
    if viewer_files:
        print(f"== look at it: .venv/bin/sdjax-view {viewer_files[0]}   (then open http://127.0.0.1:8080)")


if __name__ == "__main__":
    main()
