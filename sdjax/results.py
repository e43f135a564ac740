"""Results files under ``docs/results/``: every table in ``docs/`` is generated from one of these.

Each run records the command that produced it, the machine ("cpu" for the 2-core machine, "h100" for the
device tool's GPU), the date, and the numbers.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shlex
import sys
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent.parent / "docs" / "results"


def machine_name() -> str:
    """'h100'/'h200'/'gpu' when JAX sees such a device, else 'cpu'."""
    import jax

    dev = jax.devices()[0]
    if dev.platform == "gpu":
        kind = getattr(dev, "device_kind", "").lower()
        for tag in ("h100", "h200", "a100"):
            if tag in kind:
                return tag
        return "gpu"
    return "cpu"


def command_line() -> str:
    prog = os.path.basename(sys.argv[0])
    cli = os.path.join("sdjax", "cli", "")
    if cli in sys.argv[0] and prog.endswith(".py") and not prog.startswith("_"):  # python -m sdjax.cli.X = sdjax-X
        prog = "sdjax-" + prog[:-3]
    elif prog in ("__main__.py", "-c", "") or prog.endswith(".py"):
        prog = f"python {sys.argv[0]}"
    return " ".join([prog] + [shlex.quote(a) for a in sys.argv[1:]])


def today() -> str:
    return _dt.date.today().isoformat()


def stamp(record: dict[str, Any]) -> dict[str, Any]:
    """Add ``machine``, ``command`` and ``date`` to a record unless it already has them."""
    out = dict(record)
    out.setdefault("machine", machine_name())
    out.setdefault("command", command_line())
    out.setdefault("date", today())
    return out


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write atomically (tmp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=_default) + "\n")
    os.replace(tmp, path)
    return path


def read_json(path: str | os.PathLike, default: Any = None) -> Any:
    path = Path(path)
    if not path.exists():
        return default
    return json.loads(path.read_text())


def append_runs(path: str | os.PathLike, runs: list[dict[str, Any]], key: tuple[str, ...] = ()) -> list[dict]:
    """Append runs to a JSON list file; a run whose ``key`` fields equal an existing run's replaces it."""
    existing = read_json(path, default=[])
    if isinstance(existing, dict):
        existing = existing.get("runs", [])
    for r in runs:
        if key:
            existing = [e for e in existing if any(e.get(k) != r.get(k) for k in key)]
        existing.append(r)
    write_json(path, existing)
    return existing


def _default(o):
    import numpy as np

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")
