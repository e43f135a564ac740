"""Does C MuJoCo pass the candidates an MJX filter rejected? Re-test a sample of a shard folder in C MuJoCo.

A ``sdjax-synth`` run with ``--sim mjx`` stores every candidate and its MJX verdict (protocol ``scenediffuser``, the
preset's filter) in ``parts/*.npz``. This script draws a stratified sample, ``--per-stratum`` candidates the MJX
filter passed and as many it failed (uniformly over all objects' candidates of that stratum, fixed seed), and tests
them again in C MuJoCo twice:

* ``padded``: the scene the MJX filter saw, each object's collision pieces padded to its piece bucket
  (``sdjax.sim.shared_padding``, at most 0.5 mm of growth), so any difference is the backend (float32 MJX-JAX
  against float64 C MuJoCo);
* ``unpadded``: the scene a ``--sim mujoco`` run uses (the object's own pieces), so the difference to ``padded`` is
  the padding.

Reports, per scene, C MuJoCo's pass rate in each stratum, the agreement with MJX weighted back to the whole folder
(the strata sizes are known), and the pass rate C MuJoCo would have given the whole folder, with a 95 % interval
from the two strata's binomial errors.

    python evals/shard_backend_agreement.py --parts runs/data/multidex_like/parts --per-stratum 96

Writes ``docs/results/shard_backend_agreement.json`` (``--out``); runs are merged by (parts, machine).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sdjax.results import RESULTS_DIR, command_line, machine_name, today, write_json


def stratified_sample(success: np.ndarray, per_stratum: int, seed: int) -> dict[str, np.ndarray]:
    """Row indices of ``per_stratum`` passed and failed candidates each (fewer where a stratum is smaller), sorted."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, mask in (("mjx_pass", success), ("mjx_fail", ~success)):
        rows = np.flatnonzero(mask)
        take = min(per_stratum, len(rows))
        out[name] = np.sort(rng.choice(rows, size=take, replace=False)) if take else rows[:0]
    return out


def folder_estimate(p_pass: float, c_given_pass: float, c_given_fail: float, n_pass: int, n_fail: int) -> dict:
    """C MuJoCo's pass rate over the whole folder and its agreement with MJX, from the strata's rates.

    ``p_pass``: the MJX pass rate of the folder; ``c_given_*``: C MuJoCo's pass rate in each stratum's sample of
    ``n_*`` candidates. The 95 % interval of the folder rate combines the two binomial standard errors."""
    rate = p_pass * c_given_pass + (1 - p_pass) * c_given_fail
    agree = p_pass * c_given_pass + (1 - p_pass) * (1 - c_given_fail)
    var = sum(w ** 2 * c * (1 - c) / max(n, 1) for w, c, n in
              ((p_pass, c_given_pass, n_pass), (1 - p_pass, c_given_fail, n_fail)))
    half = 1.96 * float(np.sqrt(var))
    return {"c_pass_rate": float(rate), "c_pass_rate_95": [float(rate - half), float(rate + half)],
            "agreement": float(agree)}


def _load(parts: Path):
    from sdjax.synth import load_shard

    files = sorted(parts.glob("*.npz"))
    if not files:
        raise SystemExit(f"no shards in {parts}: pass --parts with a sdjax-synth output's parts folder")
    shards = [load_shard(f) for f in files]
    q = np.concatenate([s.qpos for s in shards])
    ok = np.concatenate([s.success_scenediffuser for s in shards])
    name = np.concatenate([np.full(len(s.qpos), s.name) for s in shards])
    return shards, q, ok, name


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--parts", default="runs/data/multidex_like/parts", help="sdjax-synth parts folder (MJX verdicts)")
    p.add_argument("--per-stratum", type=int, default=96, help="candidates re-tested per stratum (MJX pass / fail)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument("--workers", type=int, default=2, help="C MuJoCo processes")
    p.add_argument("--scenes", default="padded,unpadded", help="comma-separated: padded, unpadded")
    p.add_argument("--out", default=str(RESULTS_DIR / "shard_backend_agreement.json"), help="results JSON")
    a = p.parse_args(argv)
    scenes = [s for s in a.scenes.split(",") if s]
    if not scenes or set(scenes) - {"padded", "unpadded"}:
        p.error(f"--scenes: expected padded and/or unpadded, got {a.scenes!r}")

    from sdjax.data.objects import get_objects
    from sdjax.robots import load_hand
    from sdjax.sim import build_grasp_scene, evaluate_grasps, get_protocol, shared_padding
    from sdjax.synth import PRESETS

    cfg = PRESETS["multidex_like"]
    shards, q, ok, name = _load(Path(a.parts))
    hashes = sorted({s.settings for s in shards})
    sample = stratified_sample(ok, a.per_stratum, a.seed)
    rows = np.concatenate(list(sample.values()))
    used = sorted(set(name[rows].tolist()))
    print(f"{len(q)} candidates of {len(shards)} objects, MJX pass rate {ok.mean():.3f}; re-testing "
          f"{len(sample['mjx_pass'])} passed + {len(sample['mjx_fail'])} failed of {len(used)} objects in C MuJoCo",
          flush=True)
    hand = load_hand(cfg.hand)
    protocol = get_protocol(cfg.filter_protocol)
    objs = dict(zip(used, get_objects(used)))
    c_ok = {s: np.zeros(len(q), bool) for s in scenes}
    t0 = time.perf_counter()
    for k, n in enumerate(used):
        r = rows[name[rows] == n]
        for s in scenes:
            pad = shared_padding(objs[n]) if s == "padded" else None
            scene = build_grasp_scene(hand, objs[n], protocol, padding=pad)
            c_ok[s][r] = evaluate_grasps(None, None, q[r], protocol=protocol, scene=scene, backend="mujoco",
                                         workers=a.workers, early_exit=True).success
        print(f"  [{k + 1}/{len(used)}] {n}: {len(r)} rows, {time.perf_counter() - t0:.0f} s", flush=True)
    p_pass = float(ok.mean())
    result = {"parts": a.parts, "machine": machine_name(), "settings_hashes": hashes, "objects": len(shards),
              "candidates": int(len(q)), "mjx_pass_rate": p_pass,
              "sample": {k: int(len(v)) for k, v in sample.items()}, "seed": a.seed,
              "protocol": cfg.filter_protocol, "scenes": {}, "seconds": time.perf_counter() - t0,
              "command": command_line(), "date": today()}
    for s in scenes:
        cp = float(c_ok[s][sample["mjx_pass"]].mean()) if len(sample["mjx_pass"]) else float("nan")
        cf = float(c_ok[s][sample["mjx_fail"]].mean()) if len(sample["mjx_fail"]) else float("nan")
        est = folder_estimate(p_pass, cp, cf, len(sample["mjx_pass"]), len(sample["mjx_fail"]))
        result["scenes"][s] = {"c_pass_given_mjx_pass": cp, "c_pass_given_mjx_fail": cf, **est}
        print(f"{s}: C MuJoCo passes {cp:.3f} of MJX-passed and {cf:.3f} of MJX-failed candidates -> folder pass "
              f"rate {est['c_pass_rate']:.3f} (95 % {est['c_pass_rate_95'][0]:.3f}-{est['c_pass_rate_95'][1]:.3f}) "
              f"against MJX's {p_pass:.3f}; agreement {est['agreement']:.3f}")
    out = Path(a.out)
    old = json.loads(out.read_text()) if out.exists() else {}
    runs = [r for r in old.get("runs", []) if (r.get("parts"), r.get("machine")) != (a.parts, result["machine"])]
    write_json(out, {"runs": runs + [result]})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
