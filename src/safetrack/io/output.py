"""Run outputs at the file edge: summary.json and trajectory.npz, written atomically."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from safetrack.governor import Status
from safetrack.simulator import RECORD_FIELDS, SimulationResult


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _atomic_write(path: Path, write: Any, suffix: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """A JSON file (summary.json and every other JSON the tool writes), atomically; non-finite
    numbers become null, so the file is valid JSON (no Infinity or NaN)."""
    text = json.dumps(_jsonable(summary), indent=2, sort_keys=False, allow_nan=False) + "\n"
    _atomic_write(path, lambda tmp: Path(tmp).write_text(text), ".json")


def write_trajectory(path: Path, result: SimulationResult) -> None:
    """trajectory.npz: one array per :data:`~safetrack.simulator.RECORD_FIELDS` key, plus the
    status names and any extra arrays the run attached (e.g. lidar hits)."""
    arrays = dict(result.trajectory)
    arrays["status_names"] = np.array([s.name.lower() for s in Status])
    arrays["field_descriptions"] = np.array([f"{k}: {v}" for k, v in RECORD_FIELDS.items()])
    arrays.update(result.arrays)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    _atomic_write(path, write, ".npz")


def load_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
