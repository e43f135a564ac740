"""A persistent C MuJoCo process pool that runs grasp tests in the background.

``evaluate_grasps(..., backend="mujoco")`` starts a pool per call and waits for it. A pipeline that keeps an
accelerator busy with MJX (the synthesis filter) can instead hand the C MuJoCo tests of one batch to this pool, go on
with the next MJX batch, and collect the verdicts later, so the host's CPU cores work in parallel with the GPU:

>>> with MujocoTestPool(workers=16) as pool:
...     pending = pool.submit(scene, qpos33)      # returns at once
...     ...                                      # MJX work here
...     verdicts = pending.result()              # GraspVerdicts, rows in order

Workers are spawned (never forked: the parent has usually initialised JAX) once per pool and reused by every
``submit``; a submission is split into at least ``2 x workers`` chunks of at most ``max_chunk`` rows, so that
several submissions share the cores and a stop waits little.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import time

import numpy as np

from sdjax.sim._common import qpos33_to_sim
from sdjax.sim._scene import GraspScene

__all__ = ["MujocoTestPool", "PendingVerdicts"]


class PendingVerdicts:
    """The verdicts of one ``MujocoTestPool.submit`` call, available through ``result()``."""

    def __init__(self, scene: GraspScene, futures: list):
        self._scene, self._futures = scene, futures

    def done(self) -> bool:
        return all(f.done() for f in self._futures)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait up to ``timeout`` s (None: until done); whether every chunk finished."""
        cf.wait(self._futures, timeout=timeout)
        return self.done()

    def result(self):
        """Block until every chunk finished; the ``GraspVerdicts`` of the submitted rows, in order."""
        from sdjax.sim._evaluate import verdicts_from_trajectories
        from sdjax.sim._mujoco_backend import stack_results

        scene = self._scene
        res = [r for f in self._futures for r in f.result()]
        pos, pen, tg, fin = stack_results(res, scene.protocol.num_frames)
        return verdicts_from_trajectories(pos, pen, scene.from_sim(tg), fin, scene.protocol, "mujoco")


def _worker_pid() -> int:
    time.sleep(0.2)  # long enough that the next warm-up tasks go to other workers, not this one again
    return os.getpid()


def _cpu_only() -> None:
    # workers run C MuJoCo only; should anything in them touch JAX, keep it off the parent's accelerator
    os.environ["JAX_PLATFORMS"] = "cpu"


class MujocoTestPool:
    """``workers`` spawned processes (default: all CPU cores) running C MuJoCo grasp tests asynchronously."""

    max_chunk = 8  # rows per queued task at most, so a stop (``close(kill=True)``) or a new submission waits little

    def __init__(self, workers: int | None = None):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self._ex = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                          initializer=_cpu_only)

    def start(self) -> int:
        """Spawn the workers now instead of at the first ``submit`` (the executor starts them on demand), so that a
        timing of the tests leaves the start-up out; returns how many distinct workers answered."""
        return len({f.result() for f in [self._ex.submit(_worker_pid) for _ in range(2 * self.workers)]})

    def submit(self, scene: GraspScene, qpos33, *, early_exit: bool = False) -> PendingVerdicts:
        """Queue the grasp tests of ``qpos33`` (B, 33), MultiDex qpos in the object frame, in ``scene``
        (``early_exit``: stop each test at its first failed load phase, see ``run_one``)."""
        from sdjax.sim._mujoco_backend import _run_chunk

        q = np.asarray(qpos33, np.float64)
        if q.ndim != 2 or q.shape[1] != 33:
            raise ValueError(f"qpos33: expected (B, 33), got {q.shape}")
        q30 = scene.to_sim(qpos33_to_sim(q))
        n_chunks = min(len(q30), max(2 * self.workers, -(-len(q30) // self.max_chunk)))
        chunks = [c for c in np.array_split(np.arange(len(q30)), n_chunks) if len(c)]
        return PendingVerdicts(scene, [self._ex.submit(_run_chunk, scene, q30[c], early_exit) for c in chunks])

    def close(self, kill: bool = False) -> None:
        """Stop the workers; queued tests are dropped. Running chunks finish first, or with ``kill`` the worker
        processes are terminated at once (their results are lost)."""
        if kill:
            procs = list((getattr(self._ex, "_processes", None) or {}).values())
            self._ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join(5)
            return
        self._ex.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "MujocoTestPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close(kill=exc[0] is not None)
