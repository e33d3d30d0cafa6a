"""The compiled controller: every pool's neurons, encoders, mismatch draws and decoders, as a file.

File format: a NumPy .npz (no pickles) holding one array per field, named ``pool{i}.{field}`` and
``pool{i}.params.{name}``, plus ``header``: the UTF-8 bytes of a JSON object with the format
name and version, the package version, robot, inputs, outputs, build settings, seed, build time
and each pool's scalar metadata. Loading checks the header, the format version, every array's
presence, dtype and shape, and zip CRCs (numpy reads through zipfile, which verifies them), and
raises `CompiledFileError` with one line saying what is wrong. Saving writes a temporary file
next to the target and renames it, so an interrupted save never leaves a file that looks whole.
An optional adaptive section (`CompiledAdaptive`: the adaptive pool and its learned decoders)
is stored as ``adaptive.{field}`` / ``adaptive.params.{name}`` with its metadata under the
header's "adaptive"; such a file is format version 3, one without it stays version 2.

Runtime conventions for pool p (all arrays float64):
  s = clip(2 (x - lo) / (hi - lo) - 1, -1, 1)                 scaled input, x in `domain` order
  u = model.drive(s @ encoders.T, d)                           drive per neuron (see neurons.py);
                                                               QIF: u = r_max (e.s) / sqrt(d) [Hz]
  y_j ~= sum_i a_i decoders[i, j]                              a_i: neuron i's rate [Hz]
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spikeosc.atomic import atomic_write
from spikeosc.nef.neurons import MODELS, model_from_config

FORMAT = "spikeosc-compiled-controller"
# 2: `signals` (a layered network's intermediate signals). Version 1 files (one layer, no
# signals) still load.
# 3: an optional `adaptive` section (the adaptive pool and its learned decoders, arrays
# ``adaptive.{field}`` and ``adaptive.params.{name}``, metadata in the header's "adaptive").
# A file without one is still written as version 2, so older readers keep reading it.
FORMAT_VERSION = 2
ADAPTIVE_FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)


class CompiledFileError(ValueError):
    """A compiled controller file that is truncated, corrupt or of an incompatible version."""


@dataclass
class CompiledPool:
    domain: tuple[str, ...]
    lo: np.ndarray                 # (d,) raw-unit lower bound of each input
    hi: np.ndarray                 # (d,)
    outputs: tuple[str, ...]       # names of the outputs this pool's sub-functions add into
    functions: tuple[str, ...]     # sympy strings, one per output, in raw units of `domain`
    function_ranges: np.ndarray    # (n_out, 2)
    encoders: np.ndarray           # (N, d) unit vectors (programmable)
    neuron: str                    # "qif" | "lif"
    neuron_config: dict            # model scalars; neuron_model() rebuilds the model from them
    params: dict[str, np.ndarray]  # per-neuron arrays (N,) each: the mismatch draws
    decoders: np.ndarray           # (N, n_out): y_j ~= sum_i a_i[Hz] * decoders[i, j]
    mesh: np.ndarray               # (P, d) tuning points in scaled units
    rates: np.ndarray              # (P, N) rates [Hz] at the mesh points
    decode_error: np.ndarray       # (n_out,) held-out static RMSE, % of the function's range
    info: dict = field(default_factory=dict)  # JSON-able build facts (reg, silent, timings)

    @property
    def n_neurons(self) -> int:
        return int(self.encoders.shape[0])

    @property
    def dim(self) -> int:
        return len(self.domain)

    def model(self):
        return model_from_config(self.neuron, self.neuron_config)

    def scale(self, x: np.ndarray) -> np.ndarray:
        """Raw inputs (..., d) in `domain` order -> scaled inputs in [-1, 1]."""
        x = np.asarray(x, dtype=float)
        return np.clip(2.0 * (x - self.lo) / (self.hi - self.lo) - 1.0, -1.0, 1.0)

    def unscale(self, s: np.ndarray) -> np.ndarray:
        return self.lo + (np.asarray(s, dtype=float) + 1.0) * 0.5 * (self.hi - self.lo)

    def drive(self, x: np.ndarray) -> np.ndarray:
        """Drive u (..., N) of every neuron for raw inputs x (..., d)."""
        return self.model().drive(self.scale(x) @ self.encoders.T, self.dim)

    def decode(self, rates: np.ndarray) -> np.ndarray:
        """Outputs (..., n_out) from rates (..., N) [Hz]."""
        return np.asarray(rates, dtype=float) @ self.decoders

    def silent(self) -> np.ndarray:
        """Mask of neurons that never fire at any mesh point."""
        return ~np.any(self.rates > 0, axis=0)


@dataclass
class CompiledAdaptive:
    """The adaptive pool (`spikeosc.runtime.adaptive`): neurons over the robot state whose
    decoders are learned online, stored with what they have learned so far.

    Runtime convention: s = clip(2 (x - lo) / (hi - lo) - 1, -1, 1) for x in `inputs` order
    (q then qdot), u = model.drive(s @ encoders.T, d), tau_j = sum_i a_i decoders[i, j] with a_i
    neuron i's filtered spike rate [Hz].
    """

    inputs: tuple[str, ...]        # q0.., dq0.. (the robot's coordinates and their rates)
    outputs: tuple[str, ...]       # tau0.. (joint torques it adds into)
    lo: np.ndarray                 # (d,) raw-unit box of each input
    hi: np.ndarray                 # (d,)
    encoders: np.ndarray           # (N, d) unit vectors
    neuron: str
    neuron_config: dict
    params: dict[str, np.ndarray]  # per-neuron mismatch draws (N,) each
    decoders: np.ndarray           # (N, n_out) [N m / Hz], learned
    info: dict = field(default_factory=dict)  # mean_sq_rate, trained_s, config (JSON-able)

    @property
    def n_neurons(self) -> int:
        return int(self.encoders.shape[0])

    def model(self):
        return model_from_config(self.neuron, self.neuron_config)


_ADAPTIVE_ARRAYS = ("lo", "hi", "encoders", "decoders")


_POOL_ARRAYS = ("lo", "hi", "function_ranges", "encoders", "decoders", "mesh", "rates",
                "decode_error")


@dataclass
class CompiledController:
    robot: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    pools: list[CompiledPool]
    settings: dict
    seed: int
    version: str
    build_time_s: float
    # Intermediate signals of a layered network: outputs of some pools, inputs of others (see
    # spikeosc.factor.layered). Pool domains name robot inputs or signals; pool outputs name
    # torques or signals.
    signals: tuple[str, ...] = ()
    # The fingerprint of the robot model it was built for (spikeosc.robots.fingerprint): name,
    # digest, n, site. None for files written before fingerprints (they load, unchecked).
    model: dict | None = None
    # The adaptive pool with its learned decoders (None: the file has no adaptive section).
    adaptive: CompiledAdaptive | None = None

    def check_model(self, fingerprint: dict) -> None:
        """Raise CompiledFileError (one line naming both) if this controller was built for
        another robot model than the one with `fingerprint`."""
        if self.model is None:
            return
        if self.model.get("digest") != fingerprint.get("digest"):
            raise CompiledFileError(
                f"this controller was built for model {self.model.get('name')!r} (fingerprint "
                f"{self.model.get('digest')}), not for {fingerprint.get('name')!r} (fingerprint "
                f"{fingerprint.get('digest')}); build one for this model with spikeosc build")

    def neuron_model(self, pool_index: int):
        p = self.pools[pool_index]
        return model_from_config(p.neuron, p.neuron_config)

    @property
    def n_neurons(self) -> int:
        return sum(p.n_neurons for p in self.pools)

    # ------------------------------------------------------------------------------ save
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the file, the JSON header included, as `save` writes them."""
        arrays: dict[str, np.ndarray] = {}
        pools_meta = []
        for i, p in enumerate(self.pools):
            for name in _POOL_ARRAYS:
                arrays[f"pool{i}.{name}"] = np.ascontiguousarray(getattr(p, name), dtype=np.float64)
            for name, a in p.params.items():
                arrays[f"pool{i}.params.{name}"] = np.ascontiguousarray(a, dtype=np.float64)
            pools_meta.append({
                "domain": list(p.domain),
                "outputs": list(p.outputs),
                "functions": list(p.functions),
                "neuron": p.neuron,
                "neuron_config": p.neuron_config,
                "params": list(p.params),
                "n_neurons": p.n_neurons,
                "n_mesh_points": int(p.mesh.shape[0]),
                "info": p.info,
            })
        adaptive_meta = None
        if self.adaptive is not None:
            a = self.adaptive
            for name in _ADAPTIVE_ARRAYS:
                arrays[f"adaptive.{name}"] = np.ascontiguousarray(getattr(a, name), dtype=np.float64)
            for name, v in a.params.items():
                arrays[f"adaptive.params.{name}"] = np.ascontiguousarray(v, dtype=np.float64)
            adaptive_meta = {"inputs": list(a.inputs), "outputs": list(a.outputs), "neuron": a.neuron,
                             "neuron_config": a.neuron_config, "params": list(a.params),
                             "n_neurons": a.n_neurons, "info": a.info}
        header = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION if adaptive_meta is None else ADAPTIVE_FORMAT_VERSION,
            "version": self.version,
            "robot": self.robot,
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "signals": list(self.signals),
            "model": self.model,
            "settings": self.settings,
            "seed": int(self.seed),
            "build_time_s": float(self.build_time_s),
            "pools": pools_meta,
        }
        if adaptive_meta is not None:
            header["adaptive"] = adaptive_meta
        arrays["header"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
        return arrays

    def save(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        arrays = self.to_arrays()

        def write(tmp: str) -> None:
            with open(tmp, "wb") as fh:  # a handle: np.savez would append ".npz" to a name
                np.savez(fh, **arrays)

        return atomic_write(path, write)

    # ------------------------------------------------------------------------------ load
    @classmethod
    def load(cls, path: str | os.PathLike) -> "CompiledController":
        path = Path(path)
        where = str(path)
        if not path.is_file():
            raise CompiledFileError(f"compiled controller {where!r} does not exist")
        try:
            raw = path.read_bytes()
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zipfile.LargeZipFile) as exc:
            raise CompiledFileError(
                f"{where!r} is not a readable compiled controller (truncated or corrupt: {exc})"
            ) from None
        return cls._from_arrays(data, where)

    @classmethod
    def _from_arrays(cls, data: dict[str, np.ndarray], where: str) -> "CompiledController":
        def bad(msg: str):
            return CompiledFileError(f"{where!r}: {msg}")

        if "header" not in data:
            raise bad("no header; not a spikeosc compiled controller")
        try:
            header = json.loads(bytes(data["header"].astype(np.uint8)).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise bad(f"header is not valid JSON ({exc})") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise bad(f"header format is {header.get('format') if isinstance(header, dict) else None!r}, "
                      f"expected {FORMAT!r}")
        fv = header.get("format_version")
        if fv not in READABLE_VERSIONS:
            raise bad(f"format version {fv!r} is not supported (this spikeosc reads "
                      f"{', '.join(map(str, READABLE_VERSIONS))}); rebuild it")
        needed = ("version", "robot", "inputs", "outputs", "settings", "seed", "build_time_s", "pools")
        missing = [k for k in needed if k not in header]
        if missing:
            raise bad(f"header lacks {missing}")
        from spikeosc.nef.validate import validate_content

        validate_content(data, where)
        signals = header.get("signals", [])
        if not (isinstance(signals, list) and all(isinstance(x, str) for x in signals)):
            raise bad("header signals must be a list of names")
        known_in = set(header["inputs"]) | set(signals)
        known_out = set(header["outputs"]) | set(signals)
        pools = []
        for i, meta in enumerate(header["pools"]):
            try:
                d = len(meta["domain"])
                n_out = len(meta["outputs"])
                N = int(meta["n_neurons"])
                P = int(meta["n_mesh_points"])
                neuron = meta["neuron"]
                pnames = list(meta["params"])
            except (KeyError, TypeError) as exc:
                raise bad(f"pool {i} metadata is incomplete ({exc})") from None
            if neuron not in MODELS:
                raise bad(f"pool {i} has unknown neuron model {neuron!r}")
            unknown = [x for x in meta["domain"] if x not in known_in] + [
                x for x in meta["outputs"] if x not in known_out]
            if unknown:
                raise bad(f"pool {i} names {unknown}, which are neither inputs, outputs nor signals")
            if len(meta.get("functions", [])) != n_out:
                raise bad(f"pool {i} lists {len(meta.get('functions', []))} functions for {n_out} outputs")
            shapes = {"lo": (d,), "hi": (d,), "function_ranges": (n_out, 2), "encoders": (N, d),
                      "decoders": (N, n_out), "mesh": (P, d), "rates": (P, N),
                      "decode_error": (n_out,)}
            arrs = _checked_arrays(data, f"pool{i}.", shapes, bad)
            params = _checked_arrays(data, f"pool{i}.params.", {k: (N,) for k in pnames}, bad)
            try:
                model = model_from_config(neuron, meta["neuron_config"])
            except (TypeError, ValueError) as exc:
                raise bad(f"pool {i} neuron config cannot be used ({exc})") from None
            lacking = [k for k in model.KERNEL_PARAMS if k not in params]
            if lacking:
                raise bad(f"pool {i} lacks neuron parameters {lacking} for the {neuron} model")
            if not np.all(arrs["hi"] > arrs["lo"]):
                raise bad(f"pool {i} has an empty input range")
            pools.append(CompiledPool(
                domain=tuple(meta["domain"]), outputs=tuple(meta["outputs"]),
                functions=tuple(meta["functions"]), neuron=neuron,
                neuron_config=meta["neuron_config"], params=params, info=meta.get("info", {}),
                **arrs,
            ))
        adaptive = None
        if header.get("adaptive") is not None:
            adaptive = _adaptive_from(header["adaptive"], data, header["outputs"], bad)
        return cls(robot=header["robot"], inputs=tuple(header["inputs"]),
                   outputs=tuple(header["outputs"]), pools=pools, settings=header["settings"],
                   seed=int(header["seed"]), version=header["version"],
                   build_time_s=float(header["build_time_s"]), signals=tuple(signals),
                   model=header.get("model") if isinstance(header.get("model"), dict) else None,
                   adaptive=adaptive)


def _checked_arrays(data: dict[str, np.ndarray], prefix: str, shapes: dict[str, tuple], bad) -> dict:
    """{name: data[prefix + name]} for every name in `shapes`, each present, float64 and of its
    shape, else bad(...) naming the array."""
    out = {}
    for name, shape in shapes.items():
        key = f"{prefix}{name}"
        if key not in data:
            raise bad(f"array {key} is missing")
        a = data[key]
        if a.dtype != np.float64 or a.shape != shape:
            raise bad(f"array {key} has {a.dtype} {a.shape}, expected float64 {shape}")
        out[name] = a
    return out


def _adaptive_from(meta, data: dict[str, np.ndarray], outputs, bad) -> CompiledAdaptive:
    """The adaptive section from the header's metadata and the arrays, every part checked
    (`validate.check_adaptive` has already judged the content of what is present)."""
    if not isinstance(meta, dict):
        raise bad(f"header adaptive is a {type(meta).__name__}, expected an object")
    try:
        inputs, outs = list(meta["inputs"]), list(meta["outputs"])
        N = int(meta["n_neurons"])
        neuron = meta["neuron"]
        pnames = list(meta["params"])
    except (KeyError, TypeError, ValueError) as exc:
        raise bad(f"adaptive section metadata is incomplete ({exc})") from None
    if neuron not in MODELS:
        raise bad(f"adaptive section has unknown neuron model {neuron!r}")
    unknown = [o for o in outs if o not in outputs]
    if unknown:
        raise bad(f"adaptive section outputs {unknown} are not the controller's outputs")
    d = len(inputs)
    shapes = {"lo": (d,), "hi": (d,), "encoders": (N, d), "decoders": (N, len(outs))}
    arrs = _checked_arrays(data, "adaptive.", shapes, bad)
    params = _checked_arrays(data, "adaptive.params.", {k: (N,) for k in pnames}, bad)
    try:
        model = model_from_config(neuron, meta.get("neuron_config"))
    except (TypeError, ValueError) as exc:
        raise bad(f"adaptive section neuron config cannot be used ({exc})") from None
    lacking = [k for k in model.KERNEL_PARAMS if k not in params]
    if lacking:
        raise bad(f"adaptive section lacks neuron parameters {lacking} for the {neuron} model")
    info = meta.get("info", {})
    if not isinstance(info, dict):
        raise bad(f"adaptive section info is a {type(info).__name__}, expected an object")
    return CompiledAdaptive(inputs=tuple(inputs), outputs=tuple(outs), neuron=neuron,
                            neuron_config=meta.get("neuron_config") or {}, params=params, info=info,
                            **arrs)
