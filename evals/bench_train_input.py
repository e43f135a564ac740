"""Benchmark: the host side of ``grasp_multidex`` training (data start-up and batch building).

The device waits on the host for each batch unless the host keeps up, so the host can bound training:

* **start-up** on a machine that has only the compact object bundle (a cold GPU host: ``$SDJAX_OBJECT_BUNDLE``,
  an empty ``$SDJAX_CACHE``): ``train_data`` (load the grasps, filter them by depth, gather the object clouds),
  reading the clouds straight from the bundle (``objects.get_surface``, the current path) against loading every
  object in full, which rebuilds each SDF grid (``objects.get_objects``, what training did before);
* **batches**: milliseconds to build one batch of the preset (the ``cpu`` preset: 64 grasps, 1,024 of each
  cloud's 4,096 points, rotated by a batched matmul; also timed with the ``np.einsum`` rotation it replaced), and
  batches/s through ``sdjax.train.prefetched_batches`` with 0 (in the loop) or more host threads.

Writes ``runs`` (one record per machine) into ``--out`` (default ``docs/results/bench_train_input.json``).

    python evals/bench_train_input.py                     # needs .objbundle (python evals/device/make_carry.py)
    python evals/bench_train_input.py --workers 0,2,4,8   # on a GPU host
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from sdjax.results import RESULTS_DIR, command_line, machine_name, read_json, today, write_json


def _cold(bundle: str):
    """A fresh object cache and the bundle as the only object source; the in-memory object cache emptied."""
    from sdjax.data import objects

    os.environ[objects.BUNDLE_ENV] = bundle
    os.environ["SDJAX_CACHE"] = tempfile.mkdtemp(prefix="sdjax-cold-")
    objects._get_object_cached.cache_clear()


def _einsum_batch(data, rng, batch_size: int):
    """``GraspTrainData.batch`` as it was before 2026-12-23: the clouds rotated with ``np.einsum``."""
    import numpy as np

    i = rng.integers(0, len(data.x), size=batch_size)
    sel = np.argsort(rng.random((batch_size, data.clouds.shape[1])), axis=1)[:, : data.num_points]
    pts = np.take_along_axis(data.clouds[data.obj_index[i]], sel[..., None], axis=1)
    return np.einsum("bij,bnj->bni", data.rot[i], pts)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bundle", default=".objbundle", help="compact object bundle (python evals/device/make_carry.py)")
    p.add_argument("--preset", default="cpu", help="grasp_multidex preset whose data settings are used")
    p.add_argument("--max-penetration-mm", type=float, default=10.0, help="the depth filter of the H100 recipe")
    p.add_argument("--workers", default="0,2,4", help="host threads of prefetched_batches to time")
    p.add_argument("--batches", type=int, default=64, help="batches per timing")
    p.add_argument("--skip-full-load", action="store_true", help="do not time the full-object (SDF) load")
    p.add_argument("--out", default=str(RESULTS_DIR / "bench_train_input.json"))
    a = p.parse_args(argv)
    if not Path(a.bundle).is_dir():
        raise SystemExit(f"bench_train_input: no object bundle at {a.bundle}; build one with "
                         "`python evals/device/make_carry.py` (or pass --bundle)")
    import experiments
    from sdjax import config as config_lib
    from sdjax import train as train_lib
    from sdjax.data import objects

    gm = experiments.get("grasp_multidex")
    cfg = experiments.load_config("grasp_multidex", a.preset, {"data.max_penetration_mm": a.max_penetration_mm})
    rec: dict = {"machine": machine_name(), "cpu_count": os.cpu_count(), "preset": a.preset,
                 "batch_size": cfg.train.batch_size, "num_points": cfg.data.num_points}
    _cold(str(Path(a.bundle).resolve()))
    t0 = time.perf_counter()
    data = gm.train_data(cfg)
    rec["train_data_cold_s"] = time.perf_counter() - t0
    rec["grasps"], rec["objects"] = int(len(data.x)), len(data.object_names)
    print(f"train_data on a cold cache: {rec['train_data_cold_s']:.1f} s ({rec['grasps']} grasps, "
          f"{rec['objects']} objects)")
    if not a.skip_full_load:
        _cold(str(Path(a.bundle).resolve()))
        t0 = time.perf_counter()
        objects.get_objects(list(data.object_names))  # every SDF grid rebuilt, in threads
        rec["full_object_load_cold_s"] = time.perf_counter() - t0
        print(f"the same objects loaded in full (SDF grids rebuilt): {rec['full_object_load_cold_s']:.1f} s")
    import numpy as np

    rng = np.random.default_rng(0)
    data.batch(rng, cfg.train.batch_size)
    t0 = time.perf_counter()
    for _ in range(a.batches):
        data.batch(rng, cfg.train.batch_size)
    rec["batch_ms"] = 1000 * (time.perf_counter() - t0) / a.batches
    t0 = time.perf_counter()
    for _ in range(a.batches):
        _einsum_batch(data, rng, cfg.train.batch_size)
    rec["batch_einsum_ms"] = 1000 * (time.perf_counter() - t0) / a.batches
    print(f"one batch: {rec['batch_ms']:.1f} ms ({rec['batch_einsum_ms']:.1f} ms rotating with einsum, as before)")
    rec["prefetch"] = []
    for w in (int(v) for v in a.workers.split(",")):
        c = config_lib.replace(cfg, {"train.data_workers": w})
        t0 = time.perf_counter()
        for _ in train_lib.prefetched_batches(data, c, 0, a.batches):
            pass
        bps = a.batches / (time.perf_counter() - t0)
        rec["prefetch"].append({"data_workers": w, "batches_per_s": bps})
        print(f"prefetched_batches, {w} threads: {bps:.1f} batches/s")
    rec.update(command=command_line(), date=today())
    out = Path(a.out)
    doc = read_json(out) if out.exists() else {"runs": []}
    doc["runs"] = [r for r in doc.get("runs", []) if r.get("machine") != rec["machine"]] + [rec]
    write_json(out, doc)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
