"""Drawing: shapes traced at constant speed in a surface's frame, and the surface's perturbations.

Shapes are closed polylines in the drawing plane (u, v), in metres in the surface frame. Built-in
shapes are circle, square, star (five points) and figure-eight (a lemniscate of Gerono); any closed
polyline can come from a small file (JSON: `[[u, v], ...]` or `{"points": [[u, v], ...]}`; CSV: two
columns, an optional header). Every shape is centred on its bounding box and scaled, aspect kept,
so that its larger extent is 2 * `size`: it then lies in the square |u|, |v| <= size around the
centre of the surface, the region the scene keeps reachable. The pen moves along it at a constant
speed (arc length s = speed * t, lap after lap).

Perturbations move the surface's shaker from its rest pose by a displacement d(t) (m, world axes):

    none                     the surface stays put
    step:A[:AXES[:PERIOD]]   scripted shoves: every PERIOD s (default 2) the surface moves to the
                             next offset of +A, 0, -A, 0 along each axis in AXES (default x) in turn,
                             each move a 0.2 s minimum-jerk transition (a quick shove, not a jump)
    sine:A:F[:AXES]          A sin(2 pi F t) along AXES (default x); the k-th axis lags by k/4 cycle,
                             so "xy" moves the surface on a circle
    random:A[:FC[:AXES]]     seeded smooth random motion: white noise through a zero-phase
                             second-order low-pass at FC Hz (default 1.5), along AXES (default xyz)

A is the largest distance (m) of the surface from its rest pose, 0 < A <= 0.05 (the paper's
"~5 cm"); frequencies are at most 5 Hz. Every perturbation ramps in smoothly over its first
`ramp` seconds, starting at `start`, so the surface starts at rest under a pen that has landed.
"""

from __future__ import annotations

import csv
import json
import math
from collections import namedtuple
from dataclasses import asdict, dataclass
from pathlib import Path

import numba
import numpy as np

from spikeosc.engine import mujoco_c as C

BUILTIN_SHAPES = ("circle", "square", "star", "figure-eight")
SHAPE_ALIASES = {"figure8": "figure-eight", "eight": "figure-eight", "figure_eight": "figure-eight"}
PERTURBATION_KINDS = ("none", "step", "sine", "random")
MAX_AMPLITUDE = 0.05  # m
MAX_FREQUENCY = 5.0  # Hz
MAX_POLYLINE_POINTS = 10000


class DrawingError(ValueError):
    """A shape or perturbation that cannot be used, with a one-line explanation."""


# ------------------------------------------------------------------------------------------ shapes
def _builtin_polyline(name: str) -> np.ndarray:
    if name == "circle":
        a = np.linspace(0.0, 2 * np.pi, 721)
        return np.stack([np.cos(a), np.sin(a)], axis=1)
    if name == "square":
        return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]], dtype=float)
    if name == "star":
        # Five outer points and five inner ones; inner radius from the regular pentagram.
        k = np.arange(11)
        r = np.where(k % 2 == 0, 1.0, math.sin(math.radians(18)) / math.sin(math.radians(126)))
        a = np.pi / 2 + k * np.pi / 5
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    if name == "figure-eight":
        a = np.linspace(0.0, 2 * np.pi, 1441)
        return np.stack([np.sin(a), np.sin(a) * np.cos(a)], axis=1)
    raise DrawingError(f"unknown shape {name!r}")


def load_polyline(path: str | Path) -> np.ndarray:
    """Points (M, 2) from a JSON or CSV file; the polyline is closed if it is not already."""
    path = Path(path)
    if not path.is_file():
        raise DrawingError(f"polyline file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DrawingError(f"cannot read polyline file {str(path)!r}: {exc}") from None
    try:
        if suffix == ".json":
            doc = json.loads(text)
            pts = doc.get("points") if isinstance(doc, dict) else doc
            if pts is None:
                raise DrawingError(f"polyline file {str(path)!r} has no 'points' list")
            arr = np.array(pts, dtype=float)
        elif suffix == ".csv":
            rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
            if rows and not _is_number(rows[0][0]):
                rows = rows[1:]  # header
            arr = np.array([[float(c) for c in r] for r in rows], dtype=float)
        else:
            raise DrawingError(f"polyline file {str(path)!r} must end in .json or .csv")
    except DrawingError:
        raise
    except (ValueError, TypeError) as exc:
        detail = " ".join(str(exc).split())[:120]
        raise DrawingError(f"polyline file {str(path)!r} is malformed: expected a list of [u, v] "
                           f"number pairs ({detail})") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise DrawingError(f"polyline file {str(path)!r} is malformed: expected a list of [u, v] "
                           f"number pairs, got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DrawingError(f"polyline file {str(path)!r} has non-finite coordinates")
    if len(arr) > MAX_POLYLINE_POINTS:
        raise DrawingError(f"polyline file {str(path)!r} has {len(arr)} points; at most {MAX_POLYLINE_POINTS}")
    keep = np.ones(len(arr), dtype=bool)
    keep[1:] = np.any(np.diff(arr, axis=0) != 0, axis=1)
    arr = arr[keep]
    if not np.array_equal(arr[0], arr[-1]):
        arr = np.vstack([arr, arr[:1]])
    if len(arr) < 4:
        raise DrawingError(f"polyline file {str(path)!r} needs at least 3 distinct points")
    sv = np.linalg.svd(arr - arr.mean(axis=0), compute_uv=False)
    if sv[-1] <= 1e-9 * max(sv[0], 1e-300):
        raise DrawingError(f"polyline file {str(path)!r} has no area: its points lie on a line")
    return arr


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


@dataclass
class ShapePath:
    """A closed polyline (M, 2) in the surface frame (m), traced at constant speed (m/s)."""

    name: str
    points: np.ndarray
    speed: float

    def __post_init__(self) -> None:
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def perimeter(self) -> float:
        return float(self._cum[-1])

    @property
    def lap_time(self) -> float:
        return self.perimeter / self.speed

    def at_arclength(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Point and unit tangent at arc length(s) s (wrapping lap after lap)."""
        s = np.mod(np.asarray(s, dtype=float), self.perimeter)
        i = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self.points) - 2)
        seg = self.points[i + 1] - self.points[i]
        length = self._cum[i + 1] - self._cum[i]
        w = ((s - self._cum[i]) / length)[..., None]
        return self.points[i] + w * seg, seg / length[..., None]

    def __call__(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity (surface frame, m and m/s) at drawing time(s) t >= 0."""
        t = np.asarray(t, dtype=float)
        p, tangent = self.at_arclength(self.speed * np.maximum(t, 0.0))
        return p, np.where((t >= 0)[..., None], self.speed * tangent, 0.0)


def make_shape(shape: str, size: float = 0.04, speed: float = 0.05) -> ShapePath:
    """A built-in shape by name, or a polyline file (.json or .csv), scaled to |u|, |v| <= size."""
    if not (size > 0 and math.isfinite(size)):
        raise DrawingError(f"shape size {size} must be a positive number of metres")
    if not (speed > 0 and math.isfinite(speed)):
        raise DrawingError(f"drawing speed {speed} must be a positive number of m/s")
    key = SHAPE_ALIASES.get(shape.lower(), shape.lower())
    if key in BUILTIN_SHAPES:
        pts, name = _builtin_polyline(key), key
    elif Path(shape).suffix.lower() in (".json", ".csv"):
        pts, name = load_polyline(shape), Path(shape).stem
    else:
        raise DrawingError(f"unknown shape {shape!r}; expected one of {', '.join(BUILTIN_SHAPES)} "
                           "or a .json/.csv polyline file")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    scale = 2.0 * size / float(np.max(hi - lo))
    return ShapePath(name, (pts - 0.5 * (lo + hi)) * scale, speed)


# ------------------------------------------------------------------------------------------ perturbations
_AXIS = {"x": 0, "y": 1, "z": 2}


def _parse_axes(text: str, spec: str) -> tuple[int, ...]:
    if not text or any(c not in _AXIS for c in text) or len(set(text)) != len(text):
        raise DrawingError(f"perturbation {spec!r}: axes {text!r} must be distinct letters of x, y, z")
    return tuple(_AXIS[c] for c in text)


def _parse_float(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DrawingError(f"perturbation {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DrawingError(f"perturbation {spec!r}: {what} {text!r} is not finite")
    return v


@dataclass(frozen=True)
class Perturbation:
    """A surface motion; see the module docstring for the text form ("random:0.05" etc.)."""

    kind: str = "none"
    amplitude: float = 0.0  # m
    frequency: float = 0.0  # Hz: the sine's, or the random motion's low-pass cut-off
    axes: tuple[int, ...] = (0,)
    period: float = 2.0  # s between scripted steps
    text: str = "none"

    def to_dict(self) -> dict:
        return asdict(self)

    def displacement(self, t: np.ndarray, rng: np.random.Generator, start: float = 0.0,
                     ramp: float = 0.5) -> np.ndarray:
        """Shaker displacement (T, 3) from rest at the evenly spaced times t (s)."""
        t = np.asarray(t, dtype=float)
        d = np.zeros((len(t), 3))
        if self.kind == "none" or len(t) == 0:
            return d
        tau = t - start
        if self.kind == "sine":
            for k, ax in enumerate(self.axes):
                d[:, ax] = np.sin(2 * np.pi * self.frequency * tau - k * np.pi / 2)
        elif self.kind == "step":
            d = self._steps(tau)
        elif self.kind == "random":
            d = self._random(t, rng)
        env = _smoothstep(tau / ramp) if ramp > 0 else (tau >= 0).astype(float)
        d = d * env[:, None]
        peak = float(np.max(np.linalg.norm(d, axis=1)))
        return d * (self.amplitude / peak) if peak > 0 else d

    def _steps(self, tau: np.ndarray) -> np.ndarray:
        # Offsets cycle +A e_0, 0, -A e_0, 0, +A e_1, 0, ... (unit amplitude; scaled afterwards).
        levels = []
        for ax in self.axes:
            for sgn in (1.0, -1.0):
                e = np.zeros(3)
                e[ax] = sgn
                levels += [e, np.zeros(3)]
        levels = np.array(levels)
        n = np.floor(np.maximum(tau, 0.0) / self.period).astype(int)
        prev = np.where((n == 0)[:, None], 0.0, levels[(n - 1) % len(levels)])
        cur = levels[n % len(levels)]
        s = _minimum_jerk((np.maximum(tau, 0.0) - n * self.period) / 0.2)
        return prev + s[:, None] * (cur - prev)

    def _random(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        from scipy.signal import butter, sosfiltfilt

        dt = float(t[1] - t[0]) if len(t) > 1 else 1e-3
        pad = int(round(2.0 / dt))  # filter transients fall in the padding
        noise = rng.standard_normal((len(t) + 2 * pad, 3))
        sos = butter(2, self.frequency, fs=1.0 / dt, output="sos")
        smooth = sosfiltfilt(sos, noise, axis=0)[pad:pad + len(t)]
        d = np.zeros((len(t), 3))
        d[:, list(self.axes)] = smooth[:, list(self.axes)]
        return d


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _minimum_jerk(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def parse_perturbation(spec: str) -> Perturbation:
    """Parse "none", "step:A[:AXES[:PERIOD]]", "sine:A:F[:AXES]" or "random:A[:FC[:AXES]]"."""
    text = spec.strip().lower()
    parts = text.split(":")
    kind = parts[0]
    if kind not in PERTURBATION_KINDS:
        raise DrawingError(f"unknown perturbation {spec!r}; expected none, step:A, sine:A:F or random:A")
    if kind == "none":
        if len(parts) > 1:
            raise DrawingError(f"perturbation {spec!r}: 'none' takes no parameters")
        return Perturbation(text="none")
    usage = {"step": "step:A[:AXES[:PERIOD]]", "sine": "sine:A:F[:AXES]", "random": "random:A[:FC[:AXES]]"}[kind]
    need, most = (2, 4) if kind == "step" else (3, 4) if kind == "sine" else (2, 4)
    if not need <= len(parts) <= most:
        raise DrawingError(f"perturbation {spec!r} does not match {usage}")
    amp = _parse_float(parts[1], "amplitude", spec)
    if not 0.0 < amp <= MAX_AMPLITUDE:
        raise DrawingError(f"perturbation {spec!r}: amplitude {amp:g} m is out of range (0, {MAX_AMPLITUDE:g}] m")
    freq, period = 0.0, 2.0
    axes = (0,) if kind in ("step", "sine") else (0, 1, 2)
    if kind == "step":
        if len(parts) > 2:
            axes = _parse_axes(parts[2], spec)
        if len(parts) > 3:
            period = _parse_float(parts[3], "period", spec)
            if not 0.5 <= period <= 60.0:
                raise DrawingError(f"perturbation {spec!r}: step period {period:g} s is out of range [0.5, 60] s")
    else:
        idx_f = 2
        if len(parts) > idx_f:
            freq = _parse_float(parts[idx_f], "frequency", spec)
        else:
            freq = 1.5
        if not 0.0 < freq <= MAX_FREQUENCY:
            raise DrawingError(f"perturbation {spec!r}: frequency {freq:g} Hz is out of range (0, {MAX_FREQUENCY:g}] Hz")
        if len(parts) > 3:
            axes = _parse_axes(parts[3], spec)
    return Perturbation(kind=kind, amplitude=amp, frequency=freq, axes=axes, period=period, text=text)


# ------------------------------------------------------------------ the online surface target
# The host's target on a moving surface, for both engine backends (`experiments.draw.SurfaceTarget`
# calls `surface_targets` with these; the compiled backend, `engine.compiled`, from its loop):
# adr (B, 2) int64 addresses of each robot's MjData xpos, xmat; nbody; body the surface's body;
# hz its half-thickness (m, body centre to the top face); local (steps, 3) the target's path in
# the surface frame; alpha, dt the velocity filter's gain and the control period; started (1,)
# int64 (0 before the episode's first step), prev, vel (B, 3) the filter's state.
SurfaceParams = namedtuple("SurfaceParams", "adr nbody body hz local alpha dt started prev vel")


@numba.njit(cache=True, nogil=True)
def surface_targets(p, k, x, v):
    """x, v (B, 3): each robot's target at control step k and its filtered velocity.

    1. The surface frame from the plant's MjData (as a motion tracker reads it): R the body's
       rotation, origin o = body position + hz R[:, 2] (the centre of the top face).
    2. x = o + R local[k] (the product through BLAS, as NumPy's R @ local).
    3. The velocity, a low-pass of the difference: v = 0 at the episode's first step, else
       v += alpha ((x - x_prev) / dt - v); x_prev = x.
    """
    first = p.started[0] == 0
    for b in range(p.adr.shape[0]):
        xpos = C.f64(p.adr[b, 0] + 24 * p.body, 3)
        R = C.f64(p.adr[b, 1] + 72 * p.body, 9).reshape((3, 3))
        Rl = np.dot(R, p.local[k])
        for i in range(3):
            x[b, i] = (xpos[i] + R[i, 2] * p.hz) + Rl[i]
            if first:
                p.vel[b, i] = 0.0
            else:
                p.vel[b, i] = p.vel[b, i] + p.alpha * ((x[b, i] - p.prev[b, i]) / p.dt - p.vel[b, i])
            p.prev[b, i] = x[b, i]
            v[b, i] = p.vel[b, i]
    p.started[0] = 1
