"""Atomic outputs: a result is written to a temporary file beside its target, then renamed, so an
interrupted run never leaves a half-written file that looks whole."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from spikeosc.atomic import atomic_write


class OutputError(OSError):
    """An output directory or file that cannot be written."""


def ensure_writable_dir(path: str | Path) -> Path:
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            pass
    except OSError as exc:
        raise OutputError(f"output directory {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path


def _atomic(path: Path, write, suffix: str) -> Path:
    return atomic_write(path, write, suffix)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_json(obj: Any) -> str:
    return json.dumps(_jsonable(obj), indent=2, sort_keys=False)


def write_json(path: str | Path, obj: Any) -> Path:
    text = to_json(obj) + "\n"
    return _atomic(Path(path), lambda tmp: Path(tmp).write_text(text), ".json")


def write_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    return _atomic(Path(path), write, ".npz")


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    path = Path(path)
    return _atomic(path, lambda tmp: fig.savefig(tmp, format=path.suffix.lstrip("."), **kwargs), path.suffix)
