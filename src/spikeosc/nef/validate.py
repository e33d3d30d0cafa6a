"""Content checks for compiled controller files: what the loader's structure checks let through.

`CompiledController._from_arrays` checks that every array is present with the right dtype and
shape. `validate_content(data, where)` checks what is in them, on the raw arrays of the .npz
(``header`` and ``pool{i}.{field}``), before any object is built from them:

- header fields of the right JSON types: version, robot (non-empty strings), inputs and outputs
  (lists of distinct names), settings (object), seed (an integer >= 0: a numpy seed), build_time_s
  (a finite number >= 0), pools (a non-empty list); each pool's domain and outputs name header
  inputs and outputs, n_neurons and n_mesh_points are integers >= 1, neuron_config's numbers are
  finite;
- every array and every neuron parameter finite;
- lo < hi for every input; mesh points inside the scaled cube [-1, 1] (tolerance 1e-9);
- encoders unit vectors: | |e| - 1 | <= ENCODER_NORM_TOL;
- function ranges finite with low <= high; rates >= 0; decode errors >= 0;
- decoders bounded: |d_ij| * R <= DECODER_GAIN_BOUND * span_j, where R is the pool's peak rate on
  its mesh (Hz, at least 1) and span_j the output's range (max(high - low, |low|, |high|), at least
  SPAN_FLOOR). One neuron at its peak rate then moves an output by at most 10^4 of its range:
  ridge-regularized builds give 0.2-2 here (Neurobot, 16-256 neurons), an unregularized one tens;
  1e300 decoders, or decoders fitted to garbage rates, are far past it.

Each failure is a `CompiledFileError` with one line naming the file, the array and the problem.
`validate_controller(ctrl, where)` runs the same checks on a CompiledController in memory (what
`build` should call before it saves, so it never writes a file its own loader rejects).
"""

from __future__ import annotations

import json
import math
import numbers
from typing import Any

import numpy as np

from spikeosc.nef.compiled import _POOL_ARRAYS, CompiledFileError

ENCODER_NORM_TOL = 1e-6
DECODER_GAIN_BOUND = 1e4
SPAN_FLOOR = 1e-3  # N m: an output whose range is below this is treated as this wide
MESH_TOL = 1e-9


def _is_int(x: Any) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _names(x: Any) -> bool:
    return isinstance(x, list) and all(isinstance(v, str) and v for v in x) and len(set(x)) == len(x)


def _header(data: dict, bad) -> dict:
    if "header" not in data:
        raise bad("no header; not a spikeosc compiled controller")
    try:
        header = json.loads(bytes(np.asarray(data["header"]).astype(np.uint8)).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError, TypeError) as exc:
        raise bad(f"header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise bad(f"header is a JSON {type(header).__name__}, expected an object")
    return header


def check_header(header: dict, bad) -> None:
    """Types and ranges of the header's fields (see the module docstring)."""
    for key in ("version", "robot"):
        if key in header and not (isinstance(header[key], str) and header[key]):
            raise bad(f"header {key} is {header[key]!r}, expected a non-empty string")
    for key in ("inputs", "outputs"):
        if key in header and not _names(header[key]):
            raise bad(f"header {key} is {header[key]!r}, expected a list of distinct names")
    if "settings" in header and not isinstance(header["settings"], dict):
        raise bad(f"header settings is a {type(header['settings']).__name__}, expected an object")
    if "seed" in header and not (_is_int(header["seed"]) and header["seed"] >= 0):
        raise bad(f"header seed is {header['seed']!r}, expected an integer >= 0")
    if "build_time_s" in header:
        b = header["build_time_s"]
        if not (_is_number(b) and math.isfinite(b) and b >= 0):
            raise bad(f"header build_time_s is {b!r}, expected a finite number of seconds >= 0")
    pools = header.get("pools")
    if pools is None:
        return
    if not isinstance(pools, list) or not pools:
        raise bad(f"header pools is {pools!r}, expected a non-empty list of pools")
    # A layered network's signals are both: decoded by some pools, encoded by others.
    signals = header.get("signals") or []
    if not isinstance(signals, list):
        raise bad(f"header signals is {signals!r}, expected a list of names")
    inputs = (header.get("inputs") or []) + signals
    outputs = (header.get("outputs") or []) + signals
    for i, meta in enumerate(pools):
        if not isinstance(meta, dict):
            raise bad(f"pool {i} metadata is a {type(meta).__name__}, expected an object")
        for key in ("domain", "outputs", "params"):
            if key in meta and not _names(meta[key]):
                raise bad(f"pool {i} {key} is {meta[key]!r}, expected a list of distinct names")
        for name in meta.get("domain", []):
            if inputs and name not in inputs:
                raise bad(f"pool {i} input {name!r} is not one of the header inputs or signals")
        for name in meta.get("outputs", []):
            if outputs and name not in outputs:
                raise bad(f"pool {i} output {name!r} is not one of the header outputs or signals")
        if "functions" in meta and not (isinstance(meta["functions"], list)
                                        and all(isinstance(f, str) for f in meta["functions"])):
            raise bad(f"pool {i} functions is {meta['functions']!r}, expected a list of strings")
        for key in ("n_neurons", "n_mesh_points"):
            if key in meta and not (_is_int(meta[key]) and meta[key] >= 1):
                raise bad(f"pool {i} {key} is {meta[key]!r}, expected an integer >= 1")
        if "neuron" in meta and not isinstance(meta["neuron"], str):
            raise bad(f"pool {i} neuron is {meta['neuron']!r}, expected a model name")
        cfg = meta.get("neuron_config")
        if cfg is not None:
            if not isinstance(cfg, dict):
                raise bad(f"pool {i} neuron_config is a {type(cfg).__name__}, expected an object")
            for k, v in cfg.items():
                vals = v if isinstance(v, list) else [v]
                for x in vals:
                    if _is_number(x) and not math.isfinite(x):
                        raise bad(f"pool {i} neuron_config {k} is {v!r}, expected finite numbers")
        if "info" in meta and not isinstance(meta["info"], dict):
            raise bad(f"pool {i} info is a {type(meta['info']).__name__}, expected an object")


def _finite(key: str, a: np.ndarray, bad) -> None:
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.number):
        return  # dtype problems are the loader's to report
    if not np.all(np.isfinite(a)):
        idx = np.argwhere(~np.isfinite(a))[0]
        where = "[" + ", ".join(str(int(j)) for j in idx) + "]" if a.ndim else ""
        raise bad(f"array {key} holds a non-finite value ({float(a[tuple(idx)])!r} at {where or 'its only entry'}); "
                  "expected finite numbers")


def check_pool_arrays(i: int, arrs: dict[str, np.ndarray], params: dict[str, np.ndarray], bad) -> None:
    """Content of pool i's arrays (raw names: lo, hi, encoders, ...; params by name)."""
    for name, a in arrs.items():
        _finite(f"pool{i}.{name}", a, bad)
    for name, a in params.items():
        _finite(f"pool{i}.params.{name}", a, bad)
    lo, hi = arrs.get("lo"), arrs.get("hi")
    if lo is not None and hi is not None and np.shape(lo) == np.shape(hi):
        if not np.all(np.asarray(hi) > np.asarray(lo)):
            j = int(np.argmax(~(np.asarray(hi) > np.asarray(lo))))
            raise bad(f"array pool{i}.lo/hi: input {j} has lo {float(lo[j])!r} >= hi {float(hi[j])!r}; "
                      "expected lo < hi")
    enc = arrs.get("encoders")
    if enc is not None and np.ndim(enc) == 2 and enc.size:
        norms = np.linalg.norm(enc, axis=1)
        err = np.abs(norms - 1.0)
        if np.any(err > ENCODER_NORM_TOL):
            j = int(np.argmax(err))
            raise bad(f"array pool{i}.encoders: row {j} has norm {norms[j]:.6g}; expected unit vectors "
                      f"(within {ENCODER_NORM_TOL:g})")
    mesh = arrs.get("mesh")
    if mesh is not None and np.size(mesh) and np.max(np.abs(mesh)) > 1.0 + MESH_TOL:
        raise bad(f"array pool{i}.mesh has a point at {float(np.max(np.abs(mesh))):.6g}; expected scaled "
                  "inputs in [-1, 1]")
    fr = arrs.get("function_ranges")
    if fr is not None and np.ndim(fr) == 2 and fr.shape[1:] == (2,):
        if np.any(fr[:, 0] > fr[:, 1]):
            j = int(np.argmax(fr[:, 0] > fr[:, 1]))
            raise bad(f"array pool{i}.function_ranges: output {j} has low {float(fr[j, 0])!r} > high {float(fr[j, 1])!r}")
    rates = arrs.get("rates")
    if rates is not None and np.size(rates) and np.min(rates) < 0:
        raise bad(f"array pool{i}.rates has a negative rate ({float(np.min(rates))!r} Hz); expected rates >= 0")
    de = arrs.get("decode_error")
    if de is not None and np.size(de) and np.min(de) < 0:
        raise bad(f"array pool{i}.decode_error has a negative error ({float(np.min(de))!r} %)")
    dec = arrs.get("decoders")
    if dec is not None and fr is not None and np.ndim(dec) == 2 and np.ndim(fr) == 2 \
            and dec.shape[1] == fr.shape[0] and dec.size:
        peak = max(float(np.max(rates)) if rates is not None and np.size(rates) else 0.0, 1.0)
        span = np.maximum.reduce([fr[:, 1] - fr[:, 0], np.abs(fr[:, 0]), np.abs(fr[:, 1]),
                                  np.full(fr.shape[0], SPAN_FLOOR)])
        gain = np.max(np.abs(dec), axis=0) * peak / span
        if np.any(gain > DECODER_GAIN_BOUND):
            j = int(np.argmax(gain))
            raise bad(f"array pool{i}.decoders: output {j} has |decoder| {float(np.max(np.abs(dec[:, j]))):.3g}, "
                      f"which at the pool's peak rate {peak:.0f} Hz is {gain[j]:.3g} x the output's range "
                      f"{span[j]:.3g}; expected at most {DECODER_GAIN_BOUND:g} x")


def validate_content(data: dict[str, np.ndarray], where: str) -> None:
    """Check a compiled file's content (raw .npz arrays); CompiledFileError naming what is wrong.

    Tolerant of missing or mis-shaped arrays (the loader reports those with its own messages):
    only what is present and shaped as expected is judged here.
    """
    def bad(msg: str):
        return CompiledFileError(f"{where!r}: {msg}")

    header = _header(data, bad)
    check_header(header, bad)
    for i, meta in enumerate(header.get("pools") or []):
        arrs = {name: data[f"pool{i}.{name}"] for name in _POOL_ARRAYS if f"pool{i}.{name}" in data}
        pnames = meta.get("params") or []
        params = {name: data[f"pool{i}.params.{name}"] for name in pnames if f"pool{i}.params.{name}" in data}
        check_pool_arrays(i, arrs, params, bad)
    meta = header.get("adaptive")
    if isinstance(meta, dict):
        check_adaptive(meta, data, bad)


def check_adaptive(meta: dict, data: dict[str, np.ndarray], bad) -> None:
    """The adaptive section's content: names, finite arrays and parameters, lo < hi, unit
    encoders (the checks of a pool that apply to a pool without a mesh or target functions)."""
    for key in ("inputs", "outputs", "params"):
        if key in meta and not _names(meta[key]):
            raise bad(f"adaptive {key} is {meta[key]!r}, expected a list of distinct names")
    if "n_neurons" in meta and not (_is_int(meta["n_neurons"]) and meta["n_neurons"] >= 1):
        raise bad(f"adaptive n_neurons is {meta['n_neurons']!r}, expected an integer >= 1")
    arrs = {name: data[f"adaptive.{name}"] for name in ("lo", "hi", "encoders", "decoders")
            if f"adaptive.{name}" in data}
    params = {name: data[f"adaptive.params.{name}"] for name in meta.get("params") or []
              if f"adaptive.params.{name}" in data}
    for name, a in arrs.items():
        _finite(f"adaptive.{name}", a, bad)
    for name, a in params.items():
        _finite(f"adaptive.params.{name}", a, bad)
    lo, hi = arrs.get("lo"), arrs.get("hi")
    if lo is not None and hi is not None and np.shape(lo) == np.shape(hi) and not np.all(hi > lo):
        j = int(np.argmax(~(hi > lo)))
        raise bad(f"array adaptive.lo/hi: input {j} has lo {float(lo[j])!r} >= hi {float(hi[j])!r}; expected lo < hi")
    enc = arrs.get("encoders")
    if enc is not None and np.ndim(enc) == 2 and enc.size:
        err = np.abs(np.linalg.norm(enc, axis=1) - 1.0)
        if np.any(err > ENCODER_NORM_TOL):
            raise bad(f"array adaptive.encoders: row {int(np.argmax(err))} is not a unit vector")


def controller_arrays(ctrl) -> dict[str, np.ndarray]:
    """The raw arrays CompiledController.save would write (header included), without writing."""
    return ctrl.to_arrays()


def validate_controller(ctrl, where: str) -> None:
    """validate_content on a CompiledController in memory (before saving it to `where`)."""
    validate_content(controller_arrays(ctrl), where)


def load_validated(path):
    """CompiledController.load(path) with validate_content on the raw arrays first (so a header
    with seed "abc" or a NaN neuron parameter is one CompiledFileError, never a traceback)."""
    import io
    import zipfile
    from pathlib import Path

    from spikeosc.nef.compiled import CompiledController

    path = Path(path)
    data = None
    if path.is_file():
        try:
            with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError):
            data = None  # the loader reports it with its own message
    if data is not None:
        validate_content(data, str(path))
    try:
        return CompiledController.load(path)
    except CompiledFileError:
        raise
    except (ValueError, TypeError, KeyError) as exc:  # a field the loader converts without checking
        raise CompiledFileError(f"{str(path)!r}: {type(exc).__name__}: {exc}") from None


__all__ = ["validate_content", "validate_controller", "load_validated", "controller_arrays", "check_header", "check_pool_arrays", "check_adaptive",
           "ENCODER_NORM_TOL", "DECODER_GAIN_BOUND"]
