"""Multi-GPU scaling of grasp_multidex training and MJX grasp evaluation (issue 9), with sharded-equals-single checks.

For every device count n (default 1, 2, 4, 8, capped at the devices JAX sees; the 1-device baseline always runs in
the same call), on the first n devices of ``jax.devices()``:

* **training** (``--skip-train`` to leave out): samples/s of ``sdjax.train``'s real jitted step (``make_train_step``,
  the same function ``sdjax-train`` runs) on the grasp_multidex model (the experiment's config, optionally a
  ``--preset`` and ``--set KEY=VALUE`` overrides, e.g. a smaller model for CPU runs), data-parallel over
  ``Mesh(devices[:n], ('data',))`` at a fixed per-device batch (global batch = per-device batch x n). The state is
  replicated, the batch sharded along axis 0. Compilation and ``--warmup-steps`` are excluded; a pool of
  ``--batch-pool`` batches is put on the devices before timing, so host-side batch assembly is excluded too
  (the number is the device step throughput). By default the batches are synthetic with the experiment's shapes
  (x (B, 1, 27) in [-1, 1], points (B, n_points, 3) on a 5 cm sphere): the step's cost does not depend on the
  values; ``--data experiment`` uses the experiment's training data instead.
* **grasp evaluation** (``--skip-eval``): grasp tests/s of the MJX backend (``sdjax.sim._mjx_backend.run_batch_mjx``,
  the program ``sdjax-eval --sim mjx`` runs) with the batch (``--eval-per-device`` x n) sharded over the first n
  devices and the model replicated. The grasp set is the one of ``evals/bench_grasp_eval.py`` (closed grasps around
  a primitive, perturbed; imported from that script), tiled to the batch. Compilation is measured apart.
* **efficiency** = throughput_n / (n x throughput_1), for both.
* **equality**: (a) the loss after ``--check-steps`` training steps from the same initial state on the same batches
  (global batch ``--check-batch``) on n devices vs on one device, and the largest parameter difference; (b) the MJX
  verdicts of every row of the n-device batch vs the verdicts of the same grasps in the 1-device run.

Across hosts (``--distributed``): every host runs the same command; ``jax.distributed.initialize`` gets
``--coordinator`` / ``--num-processes`` / ``--process-id`` (or the environment variables ``JAX_COORDINATOR_ADDRESS``,
``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID``, or, with none of these, JAX's own cluster detection: SLURM, Open MPI, ...).
The device counts then refer to global devices (process 0's first); each host builds the same deterministic global
batch and feeds it to the global mesh; each host evaluates its own rows of the grasp batch on its local devices.
Only process 0 writes the results file.

Results: ``docs/results/bench_multi_gpu.json`` = {"rows": [one row per device count: gpus, train_samples_per_s,
eval_grasp_tests_per_s, train_efficiency, eval_efficiency, machine, command, date, equality, ...]}. A run replaces
the rows of its own machine name only. On the CPU, machine says e.g. "cpu, 2 forced host devices (XLA CPU devices
sharing 2 cores; not GPUs)": such rows test the code path, and their throughput is no GPU scaling figure.

Examples:
  # one GPU host, every GPU (the device script evals/device/multi_gpu.sh)
  python evals/bench_multi_gpu.py
  # CPU check of the code path with 2 forced host devices and a small model
  XLA_FLAGS=--xla_force_host_platform_device_count=2 JAX_PLATFORMS=cpu python evals/bench_multi_gpu.py --gpus 1,2 \\
      --preset demo --per-device-batch 4 --steps 3 --eval-per-device 2 --settle-frames 10 --phase-frames 5
  # two hosts with 8 GPUs each (run on both; process ids 0 and 1)
  python evals/bench_multi_gpu.py --distributed --coordinator host0:12345 --num-processes 2 --process-id 0 \\
      --gpus 1,2,4,8,16
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "results" / "bench_multi_gpu.json"
EXPERIMENT = "grasp_multidex"


def log(msg: str) -> None:
    import jax

    pid = jax.process_index() if _DIST["on"] else 0
    prefix = f"[{time.strftime('%H:%M:%S')}]" + (f"[p{pid}]" if _DIST["on"] else "")
    print(f"{prefix} {msg}", flush=True)


_DIST = {"on": False}


# ------------------------------------------------------------------------------------------------------------------
# arguments
# ------------------------------------------------------------------------------------------------------------------


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], epilog=__doc__.split("\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("device counts")
    g.add_argument("--gpus", default="1,2,4,8",
                   help="comma-separated device counts n to measure (default 1,2,4,8); counts above the number of "
                        "devices JAX sees are dropped, and 1 (the baseline) is always added")
    g = p.add_argument_group("training throughput")
    g.add_argument("--skip-train", action="store_true", help="do not measure training (no train columns)")
    g.add_argument("--preset", default=None,
                   help=f"a preset of experiments/{EXPERIMENT}.py (e.g. demo: a small model for CPU runs); default "
                        "none = the real grasp_multidex model (PointNet++ on 2048 points, 22.6 M-parameter eps-net)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="dotted config override, repeatable (e.g. --set model.d_model=64 --set model.nblocks=1)")
    g.add_argument("--per-device-batch", type=int, default=None,
                   help="training samples per device per step; global batch = this x n (default: the "
                        "experiment's train.batch_size, 128)")
    g.add_argument("--warmup-steps", type=int, default=2, help="steps run after compilation and before timing")
    g.add_argument("--steps", type=int, default=20, help="timed training steps per device count")
    g.add_argument("--batch-pool", type=int, default=2,
                   help="distinct batches put on the devices before timing and cycled through")
    g.add_argument("--data", choices=("synthetic", "experiment"), default="synthetic",
                   help="synthetic: random batches with the experiment's shapes (no dataset needed); experiment: "
                        f"{EXPERIMENT}'s own train_data (needs its dataset, e.g. --set "
                        "data.dataset=assets/grasps_small/grasps.npz)")
    g.add_argument("--no-donate", action="store_true",
                   help="do not donate the train state to the step (sdjax.train donates it)")
    g = p.add_argument_group("training equality check")
    g.add_argument("--check-steps", type=int, default=3,
                   help="training steps from the same initial state whose final loss is compared, n devices vs one "
                        "(0 = no check)")
    g.add_argument("--check-batch", type=int, default=None,
                   help="global batch of the check, the same for every n so one 1-device reference serves all "
                        "(default: the per-device batch when every count divides it, else 2 x the least common "
                        "multiple of the counts)")
    g.add_argument("--loss-tol", type=float, default=1e-3,
                   help="the check passes when |loss_n - loss_1| <= loss-tol x max(1, |loss_1|). Not 0: float32 "
                        "BatchNorm statistics reduce in another order when sharded (about 1e-6 relative at step 1 "
                        "on the CPU), and Adam turns rounding-level gradients into +-lr updates, so after 2-3 steps "
                        "the CPU checks measured 2e-7 .. 2e-5 with jax 0.11 and 1.8e-4 with jax 0.12.1 (one "
                        "parameter a whole lr step apart); a sharding error such as per-shard BatchNorm "
                        "statistics would already change the first step's loss, recorded as first_loss_abs_diff)")
    g.add_argument("--check-precision", choices=("default", "high", "highest"), default="highest",
                   help="jax.default_matmul_precision of the check runs (not of the timed runs): 'highest' keeps "
                        "GPUs from using TF32 matmuls, whose rounding would swamp the comparison; 'default' reuses "
                        "the timed programs (no extra compilation; on the CPU float32 matmuls are exact anyway)")
    g = p.add_argument_group("MJX grasp-evaluation throughput")
    g.add_argument("--skip-eval", action="store_true", help="do not measure MJX grasp evaluation (no eval columns)")
    g.add_argument("--eval-per-device", type=int, default=None,
                   help="grasps per device; the batch is this x n (default 1024 on an accelerator, 2 on the CPU)")
    g.add_argument("--eval-set-size", type=int, default=64,
                   help="distinct grasps in the set tiled to the batch (capped at --eval-per-device so the 1-device "
                        "run holds every one of them)")
    g.add_argument("--eval-repeats", type=int, default=None,
                   help="timed runs per count after the compiling one; the median run time is used (default 2 on "
                        "an accelerator; 0 on the CPU = time the first run, which excludes compilation)")
    g.add_argument("--protocol", default="scenediffuser", help="grasp-test protocol preset (scenediffuser, strict)")
    g.add_argument("--settle-frames", type=int, default=None,
                   help="override the protocol's settle frames (shorter runs for CPU smoke checks; recorded in the "
                        "protocol name)")
    g.add_argument("--phase-frames", type=int, default=None, help="override the protocol's frames per load direction")
    g.add_argument("--object", default="cylinder_large", help="primitive of the grasp set (see bench_grasp_eval.py)")
    g.add_argument("--radial-scale", type=float, default=0.625, help="scale across the object's axis")
    g.add_argument("--hand", default="shadowhand", help="hand model (a sdjax.robots.load_hand name)")
    g.add_argument("--seed", type=int, default=0, help="seed of the grasp set")
    g = p.add_argument_group("several hosts (jax.distributed)")
    g.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize before anything else touches JAX (every host runs the "
                        "same command); device counts then count global devices")
    g.add_argument("--coordinator", default=os.environ.get("JAX_COORDINATOR_ADDRESS"),
                   help="host:port of process 0's coordinator (default $JAX_COORDINATOR_ADDRESS, else JAX's cluster "
                        "detection)")
    g.add_argument("--num-processes", type=int,
                   default=int(os.environ["JAX_NUM_PROCESSES"]) if os.environ.get("JAX_NUM_PROCESSES") else None,
                   help="number of processes (hosts) (default $JAX_NUM_PROCESSES, else cluster detection)")
    g.add_argument("--process-id", type=int,
                   default=int(os.environ["JAX_PROCESS_ID"]) if os.environ.get("JAX_PROCESS_ID") else None,
                   help="this process's id, 0 .. num-processes - 1 (default $JAX_PROCESS_ID, else cluster detection)")
    g = p.add_argument_group("output")
    g.add_argument("--machine", default=None,
                   help="machine name to record (default: detected, e.g. 'h100-x4'; CPU runs are always named "
                        "'cpu, N forced host devices (...)' when XLA_FLAGS forces host devices)")
    g.add_argument("--out", default=str(DEFAULT_OUT), help="results JSON (rows of other machines are kept)")
    g.add_argument("--no-save", action="store_true", help="print only, write nothing")
    g.add_argument("--combine", nargs="+", metavar="JSON", default=None,
                   help="measure nothing: merge the rows of results files written by separate runs on the same "
                        "machine (e.g. one --skip-eval and one --skip-train run) by device count into --out; the "
                        "efficiencies keep each run's own 1-device baseline")
    a = p.parse_args(argv)
    if a.combine:
        return a
    for name in ("warmup_steps", "check_steps"):
        if getattr(a, name) < 0:
            p.error(f"--{name.replace('_', '-')}: expected >= 0, got {getattr(a, name)}")
    for name in ("steps", "batch_pool", "eval_set_size"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')}: expected >= 1, got {getattr(a, name)}")
    for name in ("per_device_batch", "eval_per_device", "check_batch"):
        v = getattr(a, name)
        if v is not None and v < 1:
            p.error(f"--{name.replace('_', '-')}: expected >= 1, got {v}")
    try:
        a.counts = sorted({int(x) for x in a.gpus.split(",") if x.strip()} | {1})
    except ValueError:
        p.error(f"--gpus: expected comma-separated integers, got {a.gpus!r}")
    if min(a.counts) < 1:
        p.error(f"--gpus: expected positive counts, got {a.gpus!r}")
    if a.skip_train and a.skip_eval:
        p.error("--skip-train and --skip-eval together leave nothing to measure")
    return a


# ------------------------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------------------------


def init_distributed(a) -> None:
    import jax

    kw = {}
    if a.coordinator:
        kw["coordinator_address"] = a.coordinator
    if a.num_processes is not None:
        kw["num_processes"] = a.num_processes
    if a.process_id is not None:
        kw["process_id"] = a.process_id
    jax.distributed.initialize(**kw)
    _DIST["on"] = True


def forced_host_devices() -> int | None:
    """The count XLA_FLAGS forces on the host platform, or None."""
    for tok in os.environ.get("XLA_FLAGS", "").split():
        if tok.startswith("--xla_force_host_platform_device_count="):
            return int(tok.split("=", 1)[1])
    return None


def machine_label(override: str | None) -> str:
    """'cpu, N forced host devices (...)' on the CPU, else e.g. 'h100-x4' or 'h100-x16, 2 hosts'."""
    import jax

    from sdjax import results

    devs = jax.devices()
    if devs[0].platform == "cpu":
        forced = forced_host_devices()
        if forced and forced > 1:
            return (f"cpu, {len(devs)} forced host devices (XLA CPU devices sharing {os.cpu_count()} cores; "
                    "not GPUs)")
        if jax.process_count() > 1:
            return (f"cpu, {len(devs)} devices in {jax.process_count()} processes (jax.distributed on CPUs; "
                    "not GPUs)")
        if override:
            return override if "cpu" in override else f"cpu ({override})"
        return "cpu"
    if override:
        return override
    hosts = jax.process_count()
    name = f"{results.machine_name()}-x{len(devs)}"
    return name + (f", {hosts} hosts" if hosts > 1 else "")


def host_value(x) -> np.ndarray:
    """A replicated (possibly not fully addressable) array as NumPy, from this process's first shard."""
    import jax

    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return np.asarray(x.addressable_shards[0].data)
    return np.asarray(x)


def host_tree(tree):
    import jax

    return jax.tree.map(host_value, tree)


BARRIER_TIMEOUT_S = 1800


def barrier(name: str) -> None:
    """Wait until every process gets here (no-op without --distributed).

    A barrier of the coordination service (jax.distributed's key-value store), not a device collective: a process
    whose devices take no part in a run (n below its first device) waits here, possibly for minutes while the others
    compile, whereas a collective's transport (Gloo on CPUs) gives up after 30 s.
    """
    if _DIST["on"]:
        from jax._src import distributed

        distributed.global_state.client.wait_at_barrier(name, BARRIER_TIMEOUT_S * 1000)


def allgather(x: np.ndarray, name: str) -> np.ndarray:
    """(P, ...) values of every process (P = 1 without --distributed)."""
    if not _DIST["on"]:
        return np.asarray(x)[None]
    from jax.experimental import multihost_utils

    barrier(name)

    return np.asarray(multihost_utils.process_allgather(np.asarray(x), tiled=False))


def broadcast(x: np.ndarray, name: str) -> np.ndarray:
    """Process 0's ``x`` on every process."""
    if not _DIST["on"]:
        return np.asarray(x)
    from jax.experimental import multihost_utils

    barrier(name)

    return np.asarray(multihost_utils.broadcast_one_to_all(np.asarray(x)))


def local_share(n: int) -> tuple[int, int]:
    """(this process's devices among the first n global devices, devices of lower processes among them)."""
    import jax

    devs = jax.devices()[:n]
    me = jax.process_index()
    mine = sum(d.process_index == me for d in devs)
    before = sum(d.process_index < me for d in devs)
    return mine, before


@dataclasses.dataclass
class SyntheticGraspData:
    """TrainData with grasp_multidex's shapes: x (B, 1, d_x) uniform in [-1, 1], points (B, N, 3) on a 5 cm sphere."""

    d_x: int
    num_points: int

    def batch(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        x = rng.uniform(-1.0, 1.0, (batch_size, 1, self.d_x)).astype(np.float32)
        v = rng.normal(size=(batch_size, self.num_points, 3))
        pts = 0.05 * v / np.linalg.norm(v, axis=-1, keepdims=True)
        return {"x": x, "points": pts.astype(np.float32)}


# ------------------------------------------------------------------------------------------------------------------
# training
# ------------------------------------------------------------------------------------------------------------------


class TrainBench:
    def __init__(self, a):
        import jax

        import experiments
        from sdjax import config as config_lib
        from sdjax import train as T

        self.a, self.T, self.config_lib = a, T, config_lib
        overrides = config_lib.overrides_from_args(a)
        self.cfg = experiments.load_config(EXPERIMENT, a.preset, overrides)
        self.overrides = overrides
        self.per_device = a.per_device_batch or self.cfg.train.batch_size
        if a.data == "synthetic":
            self.data = SyntheticGraspData(self.cfg.model.d_x, self.cfg.model.n_points)
        else:
            self.data = experiments.get(EXPERIMENT).train_data(self.cfg)
        t0 = time.perf_counter()
        self.model, state, self.tx = T.init_state(self.cfg)
        self.state0 = jax.device_get(state)  # host copy: every run starts from fresh device buffers
        self.n_params = int(sum(np.size(x) for x in jax.tree.leaves(self.state0.params)))
        step = T.make_train_step(self.cfg, self.model, self.tx)
        self.step = jax.jit(step) if a.no_donate else jax.jit(step, donate_argnums=(0,))
        log(f"{EXPERIMENT} model: {self.n_params:,} parameters (encoder {self.cfg.model.encoder}, d_model "
            f"{self.cfg.model.d_model}, {self.cfg.model.nblocks} blocks, {self.cfg.model.n_points} points), built in "
            f"{time.perf_counter() - t0:.1f} s; per-device batch {self.per_device}; data {a.data}")
        self.ref_check = None  # (loss, host params) of the one-device check run

    def _batches(self, global_batch: int, mesh, count: int, offset: int = 0):
        cfg = self.config_lib.replace(self.cfg, {"train.batch_size": global_batch})
        return [self.T.shard_batch(self.T.numpy_batch(self.data, cfg, offset + i), mesh) for i in range(count)]

    def throughput(self, n: int) -> dict:
        import jax

        T = self.T
        mesh = T.data_mesh(jax.devices()[:n])
        B = self.per_device * n
        pool = self._batches(B, mesh, self.a.batch_pool)
        state = T.replicate(self.state0, mesh)
        t0 = time.perf_counter()
        state, m = self.step(state, pool[0])
        jax.block_until_ready(m)
        first_s = time.perf_counter() - t0
        for i in range(self.a.warmup_steps):
            state, m = self.step(state, pool[(i + 1) % len(pool)])
        jax.block_until_ready((state, m))
        t0 = time.perf_counter()
        for i in range(self.a.steps):
            state, m = self.step(state, pool[i % len(pool)])
        jax.block_until_ready((state, m))
        dt = time.perf_counter() - t0
        loss = float(host_value(m["loss"]))
        if not np.isfinite(loss):
            raise FloatingPointError(f"training loss became {loss} on {n} devices")
        del state, pool
        rate = self.a.steps * B / dt
        log(f"train n={n}: global batch {B}, {self.a.steps} steps in {dt:.3f} s -> {rate:,.1f} samples/s "
            f"(first step incl. compile {first_s:.1f} s)")
        return dict(train_samples_per_s=rate, train_global_batch=B, train_per_device_batch=self.per_device,
                    train_step_s=dt / self.a.steps, train_first_step_s=first_s, train_steps_timed=self.a.steps,
                    train_final_loss=loss)

    def check_batch(self, counts) -> int:
        if self.a.check_batch:
            return self.a.check_batch
        lcm = math.lcm(*counts)  # the per-device batch when every n divides it: the 1-device check reuses n=1's program
        return self.per_device if self.per_device % lcm == 0 else 2 * lcm

    def check(self, n: int, counts) -> dict:
        """Loss after --check-steps steps on n devices (and, the first time, on one device) at the check batch."""
        import jax

        T = self.T
        Bc = self.check_batch(counts)
        if Bc % n:
            return {"train_check": f"skipped: check batch {Bc} not divisible by {n}"}

        def run(k):
            mesh = T.data_mesh(jax.devices()[:k])
            s = T.replicate(self.state0, mesh)
            losses = []
            with contextlib.ExitStack() as stack:
                if self.a.check_precision != "default":
                    stack.enter_context(jax.default_matmul_precision(self.a.check_precision))
                for b in self._batches(Bc, mesh, self.a.check_steps):
                    s, m = self.step(s, b)
                    losses.append(m["loss"])
                return [float(host_value(x)) for x in losses], host_tree(s.params)

        if self.ref_check is None:
            self.ref_check = run(1) if local_share(1)[0] else ([float("nan")] * self.a.check_steps, None)
        h1, p1 = self.ref_check
        l1 = h1[-1]
        if n == 1:
            return dict(check_batch=Bc, check_steps=self.a.check_steps, check_precision=self.a.check_precision,
                        loss_single=l1, losses_single=h1)
        hn, pn = run(n)
        ln = hn[-1]
        # losses_*[0] is computed from the identical initial state (forward + BatchNorm statistics only); the later
        # ones also carry the optimizer's response to rounding-level gradient differences
        out = dict(check_batch=Bc, check_steps=self.a.check_steps, check_precision=self.a.check_precision,
                   loss_single=l1, loss_sharded=ln, loss_abs_diff=abs(ln - l1), losses_single=h1, losses_sharded=hn,
                   first_loss_abs_diff=abs(hn[0] - h1[0]))
        if p1 is not None:
            out["params_max_abs_diff"] = max(float(np.max(np.abs(x - y))) for x, y in
                                             zip(jax.tree.leaves(p1), jax.tree.leaves(pn)))
            out["loss_equal"] = bool(abs(ln - l1) <= self.a.loss_tol * max(1.0, abs(l1)))
            out["loss_tol"] = self.a.loss_tol
        log(f"train check n={n}: loss after {self.a.check_steps} steps at batch {Bc}: 1 device {l1:.7f}, {n} devices "
            f"{ln:.7f} (|diff| {abs(ln - l1):.2e}, at step 1 {out['first_loss_abs_diff']:.2e}; params max |diff| "
            f"{out.get('params_max_abs_diff', float('nan')):.2e})")
        return out


# ------------------------------------------------------------------------------------------------------------------
# MJX grasp evaluation
# ------------------------------------------------------------------------------------------------------------------


class EvalBench:
    def __init__(self, a, accel: bool):
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import bench_grasp_eval as bge  # the grasp set of the grasp-evaluation benchmark (imported, not copied)

        from sdjax.robots import load_hand
        from sdjax.sim import build_grasp_scene, get_protocol
        from sdjax.sim._common import qpos33_to_sim

        self.a = a
        self.per_device = a.eval_per_device or (1024 if accel else 2)
        self.repeats = a.eval_repeats if a.eval_repeats is not None else (2 if accel else 0)
        pr = get_protocol(a.protocol)
        over = {k: v for k, v in (("settle_frames", a.settle_frames), ("phase_frames", a.phase_frames))
                if v is not None}
        if over:
            pr = dataclasses.replace(pr, name=pr.name + "[" + ",".join(f"{k}={v}" for k, v in over.items()) + "]",
                                     **over)
        self.protocol = pr
        t0 = time.perf_counter()
        hand = load_hand(a.hand)
        obj, half_width = bge.make_object(a.object, a.radial_scale)
        self.S = min(a.eval_set_size, self.per_device)
        grasps, n_base = bge.grasp_set(hand, obj, half_width, self.S, a.seed)
        self.scene = build_grasp_scene(hand, obj, pr)
        self.q30 = self.scene.to_sim(qpos33_to_sim(grasps))
        self.set_info = dict(object=obj.name, base_grasps=n_base, set_size=self.S, seed=a.seed, hand=a.hand,
                             levels=list(bge.LEVELS))
        log(f"grasp set: {self.S} grasps from {n_base} closed grasps around {obj.name}, protocol {pr.name} "
            f"({pr.num_frames} frames x {pr.substeps} substeps), built in {time.perf_counter() - t0:.1f} s; "
            f"{self.per_device} grasps per device")
        self.ref = None  # (success (S,), direction_ok (S, 6)) of the 1-device run

    def run(self, n: int) -> dict:
        from sdjax.sim._evaluate import verdicts_from_trajectories
        from sdjax.sim._mjx_backend import run_batch_mjx

        k, before = local_share(n)
        B = self.per_device * n
        rows = self.per_device * k
        idx = (before * self.per_device + np.arange(rows)) % self.S  # grasp index of each of this process's rows
        compile_s, run_s, mism, succ = 0.0, 0.0, 0, np.zeros(0, bool)
        times = []
        for r in range(1 + self.repeats):  # run 0 compiles (compilation is timed apart by run_batch_mjx)
            barrier(f"eval-{n}-{r}")  # every process, participating or not, so the hosts start together
            if k:
                tm: dict = {}
                pos, pen, tg, fin = run_batch_mjx(self.scene, self.q30[idx], buckets=(rows,), num_devices=k,
                                                  timings=tm)
                compile_s += tm["compile_s"]
                times.append(tm["run_s"])
        if k:
            run_s = statistics.median(times[1:]) if self.repeats else times[0]
            v = verdicts_from_trajectories(pos, pen, self.scene.from_sim(tg), fin, self.protocol, "mjx")
            succ = v.success
            if n == 1:
                self.ref = (v.success[: self.S].copy(), v.direction_ok[: self.S].copy())
        if n == 1:  # every process needs the 1-device verdicts (process 0 computed them)
            s = self.ref[0] if self.ref is not None else np.zeros(self.S, bool)
            o = self.ref[1] if self.ref is not None else np.zeros((self.S, 6), bool)
            self.ref = (broadcast(s, "ref-success").astype(bool), broadcast(o, "ref-directions").astype(bool))
        if k:
            mism = int(np.sum((succ != self.ref[0][idx]) | np.any(v.direction_ok != self.ref[1][idx], axis=1)))
        g = allgather(np.array([rows, run_s, compile_s, mism, int(np.sum(succ))], np.float64), f"gather-{n}")
        total_rows, wall = int(g[:, 0].sum()), float(g[:, 1].max())
        assert total_rows == B, (total_rows, B)
        rate = B / wall
        mism_all = int(g[:, 3].sum())
        log(f"eval n={n}: {B} grasps in {wall:.3f} s -> {rate:,.2f} grasp tests/s (compile {g[:, 2].max():.1f} s); "
            f"success {g[:, 4].sum() / B:.3f}; verdicts differing from the 1-device run: {mism_all}/{B}")
        return dict(eval_grasp_tests_per_s=rate, eval_batch=B, eval_per_device_batch=self.per_device,
                    eval_run_s=wall, eval_compile_s=float(g[:, 2].max()), eval_success_rate=float(g[:, 4].sum() / B),
                    eval_repeats=self.repeats, protocol=self.protocol.name, verdicts_compared=B,
                    verdict_mismatches=mism_all, verdicts_identical=mism_all == 0)


# ------------------------------------------------------------------------------------------------------------------
# results
# ------------------------------------------------------------------------------------------------------------------


def merge_rows(path: Path, rows: list[dict], meta: dict) -> dict:
    """Replace the rows of ``rows``' machine in the results file; keep every other machine's rows."""
    from sdjax import results

    old = results.read_json(path, default={}) or {}
    if isinstance(old, list):
        old = {"rows": old}
    machines = {r["machine"] for r in rows}
    kept = [r for r in old.get("rows", []) if r.get("machine") not in machines]
    out = {k: v for k, v in old.items() if k not in ("rows",)}
    out["rows"] = sorted(kept + rows, key=lambda r: (r.get("machine", ""), r.get("gpus", 0)))
    runs = [r for r in out.get("runs", []) if r.get("machine") not in machines]
    out["runs"] = runs + [meta]
    results.write_json(path, out)
    return out


def combine(paths: list[str], out: Path) -> dict:
    """Merge the rows of several results files by (machine, gpus): training columns from one run, evaluation columns
    from another, each with its efficiency against its own run's 1-device baseline."""
    from sdjax import results

    merged: dict = {}
    runs = []
    for path in paths:
        obj = results.read_json(path, default=None)
        if obj is None:
            log(f"combine: {path} missing, skipped")
            continue
        runs += obj.get("runs", [])
        for r in obj.get("rows", []):
            key = (r["machine"], r["gpus"])
            m = merged.setdefault(key, {})
            eq = {**m.get("equality", {}), **r.get("equality", {})}
            cmds = [c for c in (m.get("command"), r.get("command")) if c]
            m.update(r)
            m["equality"] = eq
            m["command"] = " && ".join(dict.fromkeys(" && ".join(cmds).split(" && ")))
    if not merged:
        raise SystemExit("bench_multi_gpu --combine: no rows in " + ", ".join(paths))
    rows = sorted(merged.values(), key=lambda r: (r["machine"], r["gpus"]))
    meta = {}
    for r in runs:
        meta.update({k: v for k, v in r.items() if k not in ("command", "date", "total_s")})
    meta = dict(meta, combined_from=[{k: r.get(k) for k in ("command", "date", "total_s")} for r in runs],
                command=results.command_line(), date=results.today())
    return merge_rows(out, rows, meta)


def main(argv=None) -> int:
    a = parse_args(argv)
    if a.combine:
        out = combine(a.combine, Path(a.out))
        print(f"combined {len(a.combine)} file(s) into {a.out}: {len(out['rows'])} rows")
        return 0
    if a.distributed:
        init_distributed(a)
    import jax

    from sdjax import results

    devs = jax.devices()
    accel = devs[0].platform != "cpu"
    counts = [n for n in a.counts if n <= len(devs)]
    dropped = [n for n in a.counts if n > len(devs)]
    machine = machine_label(a.machine)
    t_all = time.perf_counter()
    log(f"{len(devs)} device(s) ({devs[0].device_kind}, {jax.process_count()} process(es)); machine '{machine}'; "
        f"counts {counts}" + (f" (dropped {dropped}: not enough devices)" if dropped else ""))
    if jax.process_count() > 1 and jax.devices()[0].process_index != 0:
        raise SystemExit("bench_multi_gpu: expected process 0 to own jax.devices()[0]")

    rows = {n: {"gpus": n, "devices": n} for n in counts}
    meta = {}
    if not a.skip_train:
        tb = TrainBench(a)
        for n in counts:
            barrier(f"train-{n}")  # hosts enter each count together
            if local_share(n)[0] == 0:  # none of the first n devices is ours: that run is another host's
                continue
            rows[n].update(tb.throughput(n))
            if a.check_steps:
                rows[n]["equality"] = {"train": tb.check(n, counts)}
        barrier("train-done")
        meta.update(model_params=tb.n_params, experiment=EXPERIMENT, preset=a.preset, overrides=tb.overrides,
                    train_data=a.data, model={f.name: getattr(tb.cfg.model, f.name)
                                              for f in dataclasses.fields(tb.cfg.model)})
    if not a.skip_eval:
        eb = EvalBench(a, accel)
        for n in counts:
            r = eb.run(n)
            rows[n].setdefault("equality", {})["eval"] = {k: r.pop(k) for k in
                                                         ("verdicts_compared", "verdict_mismatches",
                                                          "verdicts_identical")}
            rows[n].update(r)
        meta.update(grasp_set=eb.set_info)

    base = rows[1]
    for n in counts:
        r = rows[n]
        for kind, key in (("train", "train_samples_per_s"), ("eval", "eval_grasp_tests_per_s")):
            if key in r and key in base:
                r[f"{kind}_efficiency"] = r[key] / (n * base[key])
    platform = devs[0].platform
    command = results.command_line()
    env = " ".join(f"{k}={os.environ[k]}" for k in ("XLA_FLAGS", "JAX_PLATFORMS", "CUDA_VISIBLE_DEVICES")
                   if os.environ.get(k))
    if env:  # the forced host devices (or the chosen GPUs) are part of the command
        command = f"{env} {command}"
    stamped = []
    for n in counts:
        r = results.stamp(dict(machine=machine, **rows[n], command=command, platform=platform, device_kind=devs[0].device_kind,
                               hosts=jax.process_count(), forced_host_devices=bool(platform == "cpu" and
                                                                                   (forced_host_devices() or 0) > 1),
                               jax=jax.__version__))
        stamped.append(r)
    meta = results.stamp(dict(machine=machine, command=command, counts=counts, total_s=time.perf_counter() - t_all, **meta))

    if jax.process_index() == 0:
        print(f"\nmachine: {machine}")
        print(f"{'n':>3} {'train samples/s':>16} {'eff':>6} {'grasp tests/s':>14} {'eff':>6}  equality")
        for r in stamped:
            eq = r.get("equality", {})
            txt = []
            if "loss_abs_diff" in eq.get("train", {}):
                txt.append(f"loss |diff| {eq['train']['loss_abs_diff']:.1e}")
            if "eval" in eq:
                txt.append(f"verdicts {'identical' if eq['eval']['verdicts_identical'] else 'DIFFER'}")
            print(f"{r['gpus']:>3} {r.get('train_samples_per_s', float('nan')):>16,.1f} "
                  f"{r.get('train_efficiency', float('nan')):>6.3f} {r.get('eval_grasp_tests_per_s', float('nan')):>14,.2f} "
                  f"{r.get('eval_efficiency', float('nan')):>6.3f}  {'; '.join(txt)}")
        if not a.no_save:
            merge_rows(Path(a.out), stamped, meta)
            log(f"wrote {a.out}")
    barrier("done")
    log(f"total {time.perf_counter() - t_all:.0f} s")
    failed = []
    for r in stamped:
        eq = r.get("equality", {})
        if eq.get("train", {}).get("loss_equal") is False:
            failed.append(f"train loss at n={r['gpus']}")
        if eq.get("eval", {}).get("verdicts_identical") is False:
            failed.append(f"grasp verdicts at n={r['gpus']}")
    if failed:
        log("EQUALITY CHECK FAILED: " + ", ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
