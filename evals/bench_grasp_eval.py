"""Grasp-test throughput (grasp tests/s) of both backends per protocol, and their agreement on a fixed grasp set.

The grasp set (deterministic in ``--seed``): a few grasps closed in simulation around a procedural primitive
(``sdjax.data.primitives``: by default ``cylinder_large`` scaled to radius 2.5 cm, 12 cm long, laid along x; no YCB
meshes needed), each perturbed with
Gaussian noise at levels 0, 0.5, 1, 2 x (1 cm translation, 0.25 rad finger joints), so some grasps pass and some fail.

* ``mujoco``: C MuJoCo, ``--workers`` processes (2 by default, the CPU machine's cores), the whole agreement set,
  timed end to end (process start-up included); ``batch`` = number of grasps.
* ``mjx``: one compiled program per batch size (compile time measured apart and recorded as ``compile_s``); the
  batch is the agreement set tiled to ``batch`` rows; ``grasp_tests_per_s = batch / run seconds``.
* agreement: the fraction of identical verdicts of the two backends over the agreement set, per protocol and
  overall.

Writes ``docs/results/bench_grasp_eval.json`` = {runs: [{machine, backend, protocol, batch, grasp_tests_per_s,
command, date, ...}], backend_agreement, agreement_set_size, ...}. Runs are merged by (machine, backend, protocol,
batch), so a run on one machine never deletes another machine's rows; the agreement is replaced only by a
measurement on a set at least as large.

Examples:
  python evals/bench_grasp_eval.py --quick                      # CPU: small MJX batch, 8-grasp agreement set
  python evals/bench_grasp_eval.py --backends mjx,mujoco --batches 1024,4096,8192 --workers 16   # GPU host
  python evals/bench_grasp_eval.py --protocols scenediffuser --mjx-impls jax,warp --batches 4096   # + MuJoCo Warp
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "results" / "bench_grasp_eval.json"
LEVELS = (0.0, 0.5, 1.0, 2.0)
SHIFTS = (-0.015, 0.0, 0.015)  # m, hand start positions along the object's axis


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def make_object(name: str, radial_scale: float):
    """SimObject of primitive ``name``, scaled by ``radial_scale`` across its symmetry axis, with that axis turned
    from z to x (the closing grasp wraps the x axis)."""
    import trimesh

    from sdjax.data.primitives import make_primitive
    from sdjax.data.sim_object import build_sim_object

    mesh = make_primitive(name)
    mesh.apply_scale([radial_scale, radial_scale, 1.0])
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0.0, 1.0, 0.0]))
    obj = build_sim_object(mesh, f"{name}_r{radial_scale:g}_x")
    half_width = float(-obj.vertices[:, 1].min())
    return obj, half_width


def grasp_set(hand, obj, half_width: float, n: int, seed: int) -> tuple[np.ndarray, int]:
    """(n, 33) perturbed closed grasps (see module docstring) and the number of closed base grasps."""
    from sdjax.sim._handmade import close_grasp, perturb_grasps

    base = []
    for s in SHIFTS:
        try:
            base.append(close_grasp(hand, obj, half_width=half_width, shift=(s, 0.0, 0.0)))
        except RuntimeError as e:
            log(f"  base grasp at shift {s:+.3f} m skipped: {e}")
    if not base:
        raise SystemExit("bench_grasp_eval: no closed base grasp could be made around the object")
    return perturb_grasps(np.stack(base), n, seed, levels=LEVELS), len(base)


def merge_results(path: Path, runs: list[dict], agreement: dict | None) -> dict:
    """Merge ``runs`` into the results file by (machine, backend, protocol, batch); keep the larger agreement set."""
    from sdjax import results

    old = results.read_json(path, default={}) or {}
    if isinstance(old, list):
        old = {"runs": old}
    key = ("machine", "backend", "protocol", "batch", "ls_iterations", "mjx_impl")
    def k_of(r):  # rows from before --mjx-impls carry no mjx_impl: they are JAX-implementation rows
        return tuple(r.get(k, "jax" if k == "mjx_impl" and r.get("backend") == "mjx" else None) for k in key)

    new_keys = {k_of(r) for r in runs}
    kept = [r for r in old.get("runs", []) if k_of(r) not in new_keys]
    out = {k: v for k, v in old.items() if k != "runs"}
    out["runs"] = kept + runs
    if agreement is not None:  # per-protocol entries (a "+warp" tag for MuJoCo Warp) merge by tag
        by_tag = {**(old.get("backend_agreement_by_protocol") or {}), **agreement["backend_agreement_by_protocol"]}
        if (agreement.get("backend_agreement") is not None
                and agreement["agreement_set_size"] >= int(old.get("agreement_set_size") or 0)):
            out.update(agreement)
        out["backend_agreement_by_protocol"] = by_tag
    results.write_json(path, out)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--backends", default="mujoco,mjx", help="comma-separated: mujoco, mjx")
    p.add_argument("--protocols", default="scenediffuser,strict",
                   help="comma-separated protocols: presets, or variants PRESET:FIELD=VALUE[:...] such as "
                        "scenediffuser:substeps=4 (sdjax.sim.get_protocol); a variant's verdicts are also compared "
                        "with C MuJoCo's under its preset (agreement_with_preset)")
    p.add_argument("--batches", default=None,
                   help="MJX batch sizes (default 1024,4096,8192 on an accelerator, 8 on CPU)")
    p.add_argument("--mjx-impls", default="jax",
                   help="comma-separated MJX implementations to run: jax (MJX's own), warp (MuJoCo Warp, needs "
                        "warp-lang; GraspProtocol.mjx_impl)")
    p.add_argument("--agreement-size", type=int, default=None, help="grasps in the agreement set (default 64; 8 quick)")
    p.add_argument("--workers", type=int, default=2, help="C MuJoCo processes")
    p.add_argument("--object", default="cylinder_large", help="primitive (sdjax.data.primitives) to grasp")
    p.add_argument("--radial-scale", type=float, default=0.625,
                   help="scale across the object's axis (default: cylinder_large -> radius 2.5 cm, 12 cm long, the "
                        "size the closing grasp is calibrated for)")
    p.add_argument("--hand", default="shadowhand")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=None,
                   help="override the protocols' Newton iterations (recorded as protocol 'NAME[it=N]')")
    p.add_argument("--max-seconds", type=float, default=240.0,
                   help="per MJX protocol: skip a batch whose projected compile + run would end past this budget (s)")
    p.add_argument("--quick", action="store_true", help="small set and batches (CPU smoke run)")
    p.add_argument("--out", default=str(DEFAULT_OUT))
    p.add_argument("--no-save", action="store_true")
    a = p.parse_args(argv)

    import jax

    from sdjax import results
    from sdjax.robots import load_hand
    from sdjax.sim import agreement_rate, build_grasp_scene, evaluate_grasps, get_protocol
    from sdjax.sim._common import qpos33_to_sim
    from sdjax.sim._evaluate import verdicts_from_trajectories
    from sdjax.sim._mjx_backend import run_batch_mjx

    machine = results.machine_name()
    accel = jax.devices()[0].platform != "cpu"
    backends = [b for b in a.backends.split(",") if b]
    protocols = [get_protocol(x) for x in a.protocols.split(",") if x]
    if a.iterations is not None:
        protocols = [dataclasses.replace(x, name=f"{x.name}[it={a.iterations}]", iterations=a.iterations)
                     for x in protocols]
    if a.batches:
        batches = [int(x) for x in a.batches.split(",")]
    else:
        batches = [1024, 4096, 8192] if accel and not a.quick else [8]
    n_agree = a.agreement_size or (8 if a.quick else 64)
    log(f"machine {machine} ({jax.devices()[0].device_kind}, {len(jax.devices())} device(s)); backends {backends}, "
        f"protocols {[x.name for x in protocols]}, MJX batches {batches}, agreement set {n_agree}")

    t0 = time.perf_counter()
    hand = load_hand(a.hand)
    obj, half_width = make_object(a.object, a.radial_scale)
    grasps, n_base = grasp_set(hand, obj, half_width, n_agree, a.seed)
    log(f"grasp set: {n_agree} grasps from {n_base} closed grasps around {obj.name} "
        f"(half width {1000 * half_width:.1f} mm), built in {time.perf_counter() - t0:.1f} s")

    runs, by_protocol, preset_verdicts = [], {}, {}

    def preset_mujoco(name):
        """C MuJoCo verdicts of preset ``name`` on the agreement set (the reference for a variant), cached."""
        if name not in preset_verdicts:
            log(f"[{name}] C MuJoCo reference for the variants: {n_agree} grasps on {a.workers} processes ...")
            preset_verdicts[name] = evaluate_grasps(hand, obj, grasps, protocol=name, backend="mujoco",
                                                    workers=a.workers)
        return preset_verdicts[name]

    for pr in protocols:
        scene = build_grasp_scene(hand, obj, pr)
        steps = pr.num_frames * pr.substeps
        solver = dict(substeps=pr.substeps, iterations=pr.iterations, ls_iterations=pr.ls_iterations)
        v_c = v_m = None
        if "mujoco" in backends:
            log(f"[{pr.name}] C MuJoCo: {n_agree} grasps on {a.workers} processes ...")
            t = time.perf_counter()
            v_c = evaluate_grasps(hand, obj, grasps, protocol=pr, scene=scene, backend="mujoco", workers=a.workers)
            dt = time.perf_counter() - t
            if ":" not in pr.name:
                preset_verdicts[pr.name] = v_c
            runs.append(results.stamp(dict(machine=machine, backend="mujoco", protocol=pr.name, batch=n_agree,
                                           grasp_tests_per_s=n_agree / dt, workers=a.workers, seconds=dt,
                                           env_steps_per_s=n_agree * steps / dt, **solver)))
            log(f"[{pr.name}] C MuJoCo: {n_agree / dt:.2f} grasp tests/s ({dt:.1f} s); "
                f"success {v_c.success.mean():.2f}")
        for impl in ([x for x in a.mjx_impls.split(",") if x] if "mjx" in backends else []):
            v_m = None
            prm = dataclasses.replace(pr, mjx_impl=impl)
            scene = build_grasp_scene(hand, obj, prm)
            tag = pr.name if impl == "jax" else f"{pr.name}+{impl}"
            q30 = scene.to_sim(qpos33_to_sim(grasps))
            budget_t0 = time.perf_counter()
            last = None  # (batch, run seconds, compile seconds)
            for b in sorted(batches):
                if last is not None:
                    proj = last[1] * b / last[0] + last[2]
                    if time.perf_counter() - budget_t0 + proj > a.max_seconds:
                        log(f"[{tag}] MJX batch {b}: skipped (projected {proj:.0f} s run exceeds "
                            f"--max-seconds {a.max_seconds:.0f})")
                        continue
                reps = -(-b // n_agree)
                qb = np.tile(q30, (reps, 1))[:b]
                log(f"[{tag}] MJX batch {b}: compiling ...")
                tm = {}
                pos, pen, targets, finite = run_batch_mjx(scene, qb, buckets=(b,), timings=tm)
                rate = b / tm["run_s"]
                log(f"[{tag}] MJX batch {b}: compile {tm['compile_s']:.1f} s, run {tm['run_s']:.1f} s -> "
                    f"{rate:.1f} grasp tests/s ({b * steps / tm['run_s']:.3g} env-steps/s)")
                runs.append(results.stamp(dict(machine=machine, backend="mjx", protocol=pr.name, batch=b,
                                               mjx_impl=impl, grasp_tests_per_s=rate, compile_s=tm["compile_s"],
                                               run_s=tm["run_s"], env_steps_per_s=b * steps / tm["run_s"],
                                               devices=len(jax.local_devices()), **solver)))
                last = (b, tm["run_s"], tm["compile_s"])
                if not a.no_save:  # after every row, so a run cut off by a time limit keeps what it measured
                    merge_results(Path(a.out), runs, None)
                if v_m is None and b >= n_agree:
                    v_m = verdicts_from_trajectories(pos[:n_agree], pen[:n_agree], scene.from_sim(targets[:n_agree]),
                                                     finite[:n_agree], prm, "mjx")
            if v_m is None:
                log(f"[{tag}] MJX: agreement set ({n_agree}) run ...")
                v_m = evaluate_grasps(hand, obj, grasps, protocol=prm, scene=scene, backend="mjx",
                                      buckets=(n_agree,))
            if v_c is not None and v_m is not None:
                rate = agreement_rate(v_c, v_m)
                by_protocol[tag] = dict(agreement=rate, n=n_agree, machine=machine,
                                        success_mujoco=float(v_c.success.mean()), success_mjx=float(v_m.success.mean()))
                if ":" in pr.name:  # a variant: how its verdicts compare with the preset it changes
                    v_ref = preset_mujoco(pr.name.split(":")[0])
                    by_protocol[tag].update(agreement_with_preset_mjx=agreement_rate(v_ref, v_m),
                                            agreement_with_preset_mujoco=agreement_rate(v_ref, v_c),
                                            success_preset_mujoco=float(v_ref.success.mean()))
                    log(f"[{tag}] verdicts equal to C MuJoCo's under {pr.name.split(':')[0]}: MJX "
                        f"{by_protocol[tag]['agreement_with_preset_mjx']:.3f}, C MuJoCo "
                        f"{by_protocol[tag]['agreement_with_preset_mujoco']:.3f}")
                differ = np.where(v_c.success != v_m.success)[0].tolist()
                log(f"[{tag}] backend agreement {rate:.3f} on {n_agree} grasps (C success {v_c.success.mean():.2f}, "
                    f"MJX {v_m.success.mean():.2f}); differing rows {differ[:20]}")

    agreement = None
    if by_protocol:
        # the headline: MJX's JAX implementation under the presets (not their variants)
        jax_rows = {k: v for k, v in by_protocol.items() if "+" not in k and ":" not in k}
        total = (sum(v["agreement"] * v["n"] for v in jax_rows.values()) / sum(v["n"] for v in jax_rows.values())
                 if jax_rows else None)
        agreement = results.stamp(dict(backend_agreement=total, agreement_set_size=n_agree,
                                       backend_agreement_by_protocol=by_protocol,
                                       agreement_set=dict(object=obj.name, base_grasps=n_base, seed=a.seed,
                                                          levels=list(LEVELS), hand=a.hand)))
        agreement = {("agreement_" + k if k in ("machine", "command", "date") else k): v for k, v in agreement.items()}
        for tag, v in by_protocol.items():
            print(f"backend agreement [{tag}]: {v['agreement']:.3f} over {n_agree} grasps")
    print(f"{'backend':10s} {'protocol':14s} {'batch':>6s} {'grasp tests/s':>14s}")
    for r in runs:
        name = r["backend"] + (f"/{r['mjx_impl']}" if r.get("mjx_impl") else "")
        print(f"{name:10s} {r['protocol']:14s} {r['batch']:6d} {r['grasp_tests_per_s']:14.2f}")
    if not a.no_save:
        merge_results(Path(a.out), runs, agreement)
        log(f"wrote {a.out}")
    log(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
