"""Build the folders the device scripts carry to the GPU machine (it has JAX with CUDA, but no mujoco and no meshes).

    python evals/device/make_carry.py            # .whl/ (~36 MB) and .objbundle/ (~12 MB)
    python evals/device/make_carry.py --arm      # also .whl_arm/ (ompl, for the arm baseline)

* ``.whl/``: mujoco 3.17.0, mujoco-mjx 3.17.0, trimesh and websockets wheels for CPython 3.12 on manylinux x86_64
  (``pip download``), plus the gymnasium-robotics 1.4.2 wheel repacked with only its two ShadowHand MJCFs, the
  meshes and textures they load, and its metadata: ``sdjax.robots`` finds the MJCFs through the distribution's
  files, and the full wheel (13 MB) is too large to carry beside the rest.
* ``.wp1/``, ``.wp2/`` (``--warp``): warp-lang 1.18.0 (the MuJoCo Warp runtime of ``GraspProtocol(mjx_impl="warp")``)
  without its examples, tests and CPU-kernel compiler (warp-clang), as one ``tar.xz`` (about 84 MB) cut in two
  parts (58 + 20 MiB): the first fills one staging call (``evals/device/warp_stage.sh``), the second rides with
  ``.whl/`` in the next call on the same warm machine, whose ``evals/device/setup.sh`` unpacks both.
* ``.whlxz/site.tar.xz`` (``--site``): the wheels of ``.whl/`` installed (``pip install --target``) and packed as
  one ``tar.xz``: about 18 MB against 37 MB of wheels, so a call that carries it instead of ``.whl/`` has room for
  a checkpoint and the unseen objects beside the working tree. ``evals/device/setup.sh`` unpacks it into
  ``/tmp/site`` when no ``.whl/`` is carried.
* ``.objbundle/``: every library object in compact form (``python -m sdjax.data.objects --export-bundle``); the
  first build of the objects (convex decomposition, SDF) takes a while on a CPU and is cached.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PLATFORM = ["--only-binary=:all:", "--python-version", "3.12", "--implementation", "cp", "--platform",
            "manylinux_2_28_x86_64", "--platform", "manylinux2014_x86_64"]
HAND_DIRS = ("gymnasium_robotics/envs/assets/adroit_hand/", "gymnasium_robotics/envs/assets/hand/")


def hand_asset_files() -> set[str]:
    """Wheel paths of the mesh and texture files the ``shadowhand`` and ``openai`` hand specs load (the installed
    package's hands, after ``sdjax.robots`` removes everything that is not the hand)."""
    import os

    from sdjax.robots import load_hand

    keep = set()
    for name in ("shadowhand", "openai"):
        spec = load_hand(name).spec()
        base = Path(spec.modelfiledir)
        for folder, files in ((spec.meshdir, [m.file for m in spec.meshes]),
                              (spec.texturedir, [t.file for t in spec.textures])):
            for f in files:
                if f:
                    full = Path(os.path.normpath(base / folder / f))
                    keep.add(full.as_posix().split("site-packages/", 1)[1])
    return keep


def pip_download(dest: Path, *reqs: str, platform: bool = True) -> None:
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "-d", str(dest), *reqs]
    subprocess.run(cmd + (PLATFORM if platform else []), check=True)


def repack_gymnasium_robotics(src: Path, dest: Path) -> Path:
    """The wheel ``src`` with only the ShadowHand MJCFs, the meshes and textures they use and its dist-info, RECORD
    rewritten for what is kept."""
    out = dest / src.name
    assets = hand_asset_files()

    def kept(f: str) -> bool:
        return (".dist-info/" in f or f in assets
                or (f.endswith(".xml") and f.startswith(HAND_DIRS) and f.count("/") == 4))

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        info = [i for i in zin.infolist() if kept(i.filename)]
        record_name = next(i.filename for i in info if i.filename.endswith(".dist-info/RECORD"))
        rows = []
        for i in info:
            if i.filename == record_name:
                continue
            data = zin.read(i)
            zout.writestr(i, data)
            digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            rows.append(f"{i.filename},sha256={digest},{len(data)}")
        rows.append(f"{record_name},,")
        zout.writestr(record_name, "\n".join(rows) + "\n")
    return out


# A device call carries 64 MiB with the tree (~5.5 MB): the first part fills a call by itself, the second rides with
# the mujoco, mujoco-mjx and trimesh wheels of .whl/ (34.7 MB).
WARP_PART_BYTES = 58 * 2**20
WARP_DROP = ("warp/examples/", "warp/tests/", "warp/bin/warp-clang.so")


def tar_xz(src: Path, out: Path, preset: int) -> None:
    """Pack the entries of the folder ``src`` (named as in it, sorted) into the xz tarball ``out``."""
    import lzma
    import tarfile

    with lzma.open(out, "wb", preset=preset) as f, tarfile.open(fileobj=f, mode="w") as tar:
        for item in sorted(src.iterdir()):
            tar.add(item, arcname=item.name)


def warp_parts(dest_root: Path) -> list[Path]:
    """``.wp1/warp.tar.xz.part``, ``.wp2/...``: warp-lang 1.18.0 without ``warp/examples``, ``warp/tests`` and
    ``warp/bin/warp-clang.so`` (the LLVM that compiles CPU kernels: warp loads it only if present, and the GPU
    route never runs a CPU kernel), tar + xz, cut into parts of ``WARP_PART_BYTES``."""
    import shutil

    with tempfile.TemporaryDirectory() as tmp:
        pip_download(Path(tmp), "warp-lang==1.18.0")
        src = next(Path(tmp).glob("warp_lang-*.whl"))
        pkg = Path(tmp) / "pkg"
        with zipfile.ZipFile(src) as z:
            z.extractall(pkg, [n for n in z.namelist() if not n.startswith(WARP_DROP)])
        blob = Path(tmp) / "warp.tar.xz"
        tar_xz(pkg, blob, preset=6)
        data = blob.read_bytes()
    out = []
    for i in range(0, len(data), WARP_PART_BYTES):
        d = dest_root / f".wp{i // WARP_PART_BYTES + 1}"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir()
        (d / "warp.tar.xz.part").write_bytes(data[i:i + WARP_PART_BYTES])
        out.append(d)
    return out


def site_xz(dest_root: Path) -> Path:
    """``.whlxz/site.tar.xz``: every wheel of ``.whl/`` installed into a temporary target folder and packed as one
    xz tarball (the wheels' zip deflate leaves the shared libraries twice as large)."""
    wheels = sorted(str(p) for p in (dest_root / ".whl").glob("*.whl"))
    if not wheels:
        raise SystemExit("--site: no wheels in .whl/; run `python evals/device/make_carry.py` first")
    out = dest_root / ".whlxz" / "site.tar.xz"
    out.parent.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-compile",
                        "--target", tmp, *wheels], check=True)
        tar_xz(Path(tmp), out, preset=9)
    return out


def eval_carry(run_dir: Path) -> int:
    """The ``--eval-only`` folders (see its help); prints their sizes."""
    import shutil

    import experiments
    from sdjax import checkpoint
    from sdjax.data.objects import bundle_path
    from sdjax.train import export_sampling_checkpoint

    step = checkpoint.latest_step(run_dir)
    if step is None:
        raise SystemExit(f"--eval-only: no checkpoint under {run_dir / 'checkpoints'}")
    dst = ROOT / "runs" / f"{run_dir.name}_ema{step}"
    if dst.exists():
        shutil.rmtree(dst)
    export_sampling_checkpoint(run_dir, dst, step)
    bundle, out = ROOT / ".objbundle", ROOT / ".objbundle_unseen"
    if not bundle.is_dir():
        raise SystemExit("--eval-only: build .objbundle/ first (python evals/device/make_carry.py)")
    out.mkdir(exist_ok=True)
    _, unseen = experiments.get("grasp_multidex")._split_objects("multidex")
    for name in unseen:
        shutil.copy2(bundle_path(name, bundle), out)
    for d in (dst, out):
        print(f"{d.relative_to(ROOT)}: {sum(p.stat().st_size for p in d.rglob('*') if p.is_file()) / 2**20:.1f} MiB")
    return 0


def training_set_carry(out_dir: Path, overrides: list[str]) -> int:
    """The ``--training-set`` folder (see its help); prints its size."""
    import experiments

    kv = {}
    for o in overrides:
        k, sep, v = o.partition("=")
        if not sep or not k.startswith("data."):
            raise SystemExit(f"--set: expected data.FIELD=VALUE, got {o!r}")
        kv[k] = v
    cfg = experiments.load_config("grasp_multidex", None, kv)
    path = experiments.get("grasp_multidex").export_training_set(cfg, out_dir)
    size = sum(p.stat().st_size for p in out_dir.iterdir() if p.is_file())
    from sdjax.data.grasp_dataset import load_grasp_dataset

    ds = load_grasp_dataset(path)
    print(f"{out_dir}: {len(ds)} grasps of {len(set(ds.object_name.tolist()))} objects, {size / 2**20:.2f} MiB")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arm", action="store_true", help="also build .whl_arm/ (ompl 2.0.1)")
    ap.add_argument("--no-bundle", action="store_true", help="skip .objbundle/")
    ap.add_argument("--warp", action="store_true", help="also build .wp1/, .wp2/ (warp-lang in two parts)")
    ap.add_argument("--warp-only", action="store_true", help="build only .wp1/, .wp2/")
    ap.add_argument("--eval-only", metavar="RUN_DIR", default=None,
                    help="build only what evaluating a trained grasp_multidex model needs beside .whl/: "
                         "runs/<name>_ema<step>/, a sampling-only copy of RUN_DIR's latest checkpoint "
                         "(sdjax.train.export_sampling_checkpoint, about 11 MB for the cpu preset against 41 MB), "
                         "and .objbundle_unseen/, the 10 unseen objects of .objbundle/ (2.3 MB); carry both with "
                         ".whl and run `mv .objbundle_unseen .objbundle` first on the device")
    ap.add_argument("--site", action="store_true",
                    help="build only .whlxz/site.tar.xz: .whl/ installed and packed as one tar.xz (about half the "
                         "size of the wheels; carry it instead of .whl)")
    ap.add_argument("--training-set", metavar="OUT_DIR", default=None,
                    help="build only OUT_DIR/grasps.npz + object_pcds_nors.pkl: the grasps grasp_multidex training "
                         "keeps under the --set data filters, with their objects' training clouds, so that a call "
                         "trains on them (--data.dataset OUT_DIR/grasps.npz) without the full dataset, its label "
                         "files or the seen objects' bundle entries (experiments.grasp_multidex.export_training_set)")
    ap.add_argument("--set", action="append", default=[], metavar="data.FIELD=VALUE",
                    help="a data filter for --training-set, e.g. --set data.min_robustness=1 (repeatable)")
    a = ap.parse_args(argv)
    if a.training_set:
        return training_set_carry(Path(a.training_set), a.set)
    if a.site:
        out = site_xz(ROOT)
        print(f"{out.relative_to(ROOT)}: {out.stat().st_size / 2**20:.1f} MiB")
        return 0
    if a.eval_only:
        return eval_carry(Path(a.eval_only))
    if a.warp or a.warp_only:
        for d in warp_parts(ROOT):
            print(f"{d.name}: {(d / 'warp.tar.xz.part').stat().st_size / 2**20:.1f} MiB")
        if a.warp_only:
            return 0
    whl = ROOT / ".whl"
    whl.mkdir(exist_ok=True)
    pip_download(whl, "mujoco==3.17.0", "mujoco-mjx==3.17.0", "trimesh", "websockets")
    with tempfile.TemporaryDirectory() as tmp:
        pip_download(Path(tmp), "gymnasium-robotics==1.4.2", platform=False)
        src = next(Path(tmp).glob("gymnasium_robotics-*.whl"))
        print("repacked", repack_gymnasium_robotics(src, whl))
    if a.arm:
        (ROOT / ".whl_arm").mkdir(exist_ok=True)
        pip_download(ROOT / ".whl_arm", "ompl==2.0.1")
    if not a.no_bundle:
        subprocess.run([sys.executable, "-m", "sdjax.data.objects", "--export-bundle", str(ROOT / ".objbundle"),
                        "--list", "all", "--compact"], check=True)
    size = sum(p.stat().st_size for d in (".whl", ".whl_arm", ".objbundle") if (ROOT / d).exists()
               for p in (ROOT / d).rglob("*") if p.is_file())
    print(f"carry folders: {size / 2**20:.1f} MiB in all (a device call carries at most 64 MiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
