"""Would a cheap gate before the physics filter raise the synthesizer's pass rate? Read the shards and find out.

A gate keeps the candidates whose final synthesis energy (or simulator initial penetration) lies below a quantile
and sends only those to the physics test. It pays when the kept candidates pass far more often than all of them,
and costs the validated grasps it throws away. This script reads every shard of a ``sdjax-synth`` output
(``parts/*.npz``: all candidates, final energies, verdicts), and for each quantile reports the kept fraction, the
pass rate (protocol ``scenediffuser``) of the kept candidates and the validated grasps lost.

    sdjax-synth --preset small --out runs/data/small
    python evals/synth_gate.py --parts runs/data/small/parts

Writes ``docs/results/synth_gate.json`` (``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sdjax.results import RESULTS_DIR, command_line, today, write_json

QUANTILES = (30, 50, 70, 90)


def gate_table(score: np.ndarray, success: np.ndarray, quantiles=QUANTILES) -> list[dict]:
    """Rows for keeping ``score <= percentile(score, q)``: kept fraction, pass rate kept, validated lost."""
    rows = []
    for q in quantiles:
        keep = score <= np.percentile(score, q)
        rows.append({"quantile": q, "kept": float(keep.mean()), "pass_rate_kept": float(success[keep].mean()),
                     "validated_lost": int((success & ~keep).sum()), "validated": int(success.sum())})
    return rows


def main(argv=None) -> int:
    from sdjax.synth import load_shard

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--parts", default="runs/data/small/parts", help="folder of a sdjax-synth run's shards")
    p.add_argument("--out", default=str(RESULTS_DIR / "synth_gate.json"))
    a = p.parse_args(argv)
    files = sorted(Path(a.parts).glob("*.npz"))
    if not files:
        raise SystemExit(f"no shards in {a.parts}; build them with `sdjax-synth --preset small --out runs/data/small`")
    shards = [load_shard(f) for f in files]
    energy = np.concatenate([s.energy for s in shards])
    pen = np.concatenate([s.init_penetration for s in shards])
    ok = np.concatenate([s.success_scenediffuser for s in shards]).astype(bool)
    per_object = {s.name: {"candidates": len(s.qpos), "validated": s.num_validated,
                           "energy_median_pass": float(np.median(s.energy[s.success_scenediffuser]))
                           if s.num_validated else None,
                           "energy_median_fail": float(np.median(s.energy[~s.success_scenediffuser]))}
                  for s in shards}
    res = {"parts": str(a.parts), "candidates": int(len(ok)), "pass_rate": float(ok.mean()),
           "energy_gate": gate_table(energy, ok), "penetration_gate": gate_table(pen, ok),
           "per_object": per_object, "command": command_line(), "date": today()}
    print(f"{len(ok)} candidates of {len(shards)} objects, pass rate {ok.mean():.3f}")
    for key in ("energy_gate", "penetration_gate"):
        print(f"\n{key}: keep score <= quantile | kept | pass rate of kept | validated lost")
        for r in res[key]:
            print(f"  p{r['quantile']:<3d} {r['kept']:.2f}  {r['pass_rate_kept']:.3f}  "
                  f"{r['validated_lost']} / {r['validated']}")
    write_json(a.out, res)
    print(f"\nwrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
