"""compile_controller: a factorization in, a CompiledController (every pool built) out."""

from __future__ import annotations

import time
from typing import Callable

import numba
import numpy as np
import sympy

import spikeosc
from spikeosc.nef.compiled import CompiledController, CompiledPool
from spikeosc.nef.encoders import basis_pursuit_select, random_encoders
from spikeosc.nef.neurons import MODELS
from spikeosc.nef.solvers import LstsqL2, choose_reg
from spikeosc.nef.tuning import (DEFAULT_DT, DEFAULT_SETTLE, DEFAULT_WINDOW, mesh,
                                 response_matrix)

# Time over which spike noise in the decoded torques matters when `reg` is chosen: a few of the
# closed loop's time constants (kp = 60 N/m on 0.5-2.4 kg gives 5-11 rad/s, ~0.1-0.2 s), over
# which the arm itself averages the torque noise. See solvers.spike_noise_var. Measured on
# Neurobot (256 QIF/pool, 20 reaches): static-only validation picks reg ~0.003 and the reaching
# RMSE is 1.1-1.6x the analytical controller's; 0.3 s picks reg 0.03 (static error <= 2.1 %)
# and gives 0.92-1.02x; 0.1 s picks reg 0.1 (lower torque noise, but static error 4.5 %).
DEFAULT_NOISE_T_AVG = 0.3

# Memory the builds of one group of pools hold between drawing their basis-pursuit candidates and
# selecting from them (their closed-form rates and the lasso's standardized copy). The larger the
# group, the better the one-core selections share the cores: Neurobot seed 0's five lasso fits
# took 0.09 / 0.04 / 0.08 / 0.05 / 0.13 s on one core (load average 2), so 0.25 s on two threads
# in one group (its 80 MB) against 0.29 s in pairs. 128 MB is small beside any machine this runs on, and holds a
# large robot (FR3: 135 pools) to 8 pools at a time.
SELECT_GROUP_BYTES = 128 * 2**20

ENCODER_METHODS = ("basis-pursuit", "random")
TUNING_METHODS = ("measured", "analytic")


def pool_function(domain: tuple[str, ...], exprs) -> Callable[[np.ndarray], np.ndarray]:
    """Vectorized f(X (P, d) raw units) -> (P, n_out) for sympy expressions over `domain`."""
    exprs = [sympy.sympify(e) for e in exprs]
    by_name = {}
    for e in exprs:
        for s in e.free_symbols:
            by_name[s.name] = s
    unknown = sorted(set(by_name) - set(domain))
    if unknown:
        raise ValueError(f"sub-function uses {unknown}, which are not in the pool domain {list(domain)}")
    syms = [by_name.get(n, sympy.Symbol(n)) for n in domain]
    fns = [sympy.lambdify(syms, e, modules="numpy", docstring_limit=0) for e in exprs]

    def f(X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(X)
        cols = [X[:, k] for k in range(X.shape[1])]
        return np.stack([np.broadcast_to(np.asarray(fn(*cols), dtype=float), (X.shape[0],))
                         for fn in fns], axis=1)

    return f


def _pool_fields(pool) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, tuple[str, ...], list, np.ndarray]:
    domain = tuple(pool.domain)
    lo = np.array([float(pool.ranges[v][0]) for v in domain])
    hi = np.array([float(pool.ranges[v][1]) for v in domain])
    outputs = tuple(pool.functions)
    exprs = [pool.functions[o] for o in outputs]
    fr = np.array([[float(pool.function_ranges[o][0]), float(pool.function_ranges[o][1])]
                   for o in outputs]) if outputs else np.zeros((0, 2))
    return domain, lo, hi, outputs, exprs, fr


def decode_error_pct(Y_hat: np.ndarray, Y: np.ndarray, function_ranges: np.ndarray) -> np.ndarray:
    """RMSE per output as a percentage of the output's range."""
    width = function_ranges[:, 1] - function_ranges[:, 0]
    width = np.where(width > 0, width, np.ptp(Y, axis=0))
    width = np.where(width > 0, width, 1.0)
    return 100.0 * np.sqrt(np.mean((Y_hat - Y) ** 2, axis=0)) / width


class _PoolBuild:
    """One pool's build: the constructor is step 1 of `compile_controller`, then a method per
    step (draw and select: step 2; tune: 3; solve: 4; score: 5), called in that order. The pool
    draws from its own `rng` in that order, so the steps of several pools can interleave
    (`_build_pools`) without changing a bit of any of them."""

    def __init__(self, pool, *, neurons: int = 256, neuron: str = "qif",
                 encoders: str = "basis-pursuit", tuning: str = "measured",
                 rng: np.random.Generator, n_mesh: int = 10, reg: float | None = None,
                 candidates: int = 4, n_test: int = 300, neuron_config: dict | None = None,
                 tuning_kwargs: dict | None = None,
                 noise_t_avg: float | None = DEFAULT_NOISE_T_AVG,
                 noise_mode: str = "probabilistic"):
        if neuron not in MODELS:
            raise ValueError(f"unknown neuron {neuron!r}; expected one of {', '.join(MODELS)}")
        if encoders not in ENCODER_METHODS:
            raise ValueError(f"unknown encoders {encoders!r}; expected one of {', '.join(ENCODER_METHODS)}")
        if tuning not in TUNING_METHODS:
            raise ValueError(f"unknown tuning {tuning!r}; expected one of {', '.join(TUNING_METHODS)}")
        if neurons < 1:
            raise ValueError(f"neurons must be at least 1, got {neurons}")
        self.model = MODELS[neuron](**(neuron_config or {}))
        self.neurons, self.neuron, self.encoders, self.tuning = neurons, neuron, encoders, tuning
        self.rng, self.reg, self.candidates, self.n_test = rng, reg, candidates, n_test
        self.tk = dict(tuning_kwargs or {})
        self.noise_t_avg, self.noise_mode = noise_t_avg, noise_mode
        self.domain, self.lo, self.hi, self.outputs, self.exprs, self.fr = _pool_fields(pool)
        # step 1: the mesh and the regression targets on it
        self.f = pool_function(self.domain, self.exprs)
        t0 = time.perf_counter()
        self.S = mesh(len(self.domain), n_mesh)
        self.Y = self.f(self._raw(self.S))
        self.t_select = time.perf_counter() - t0
        # what the candidates' rates and their standardized copy take until the selection
        n_cand = max(int(candidates) * neurons, neurons) if encoders == "basis-pursuit" else 0
        self.select_bytes = 2 * 8 * self.S.shape[0] * n_cand

    def _raw(self, s):
        return self.lo + (s + 1.0) * 0.5 * (self.hi - self.lo)

    def draw(self) -> None:
        """Step 2a: the neurons' mismatch and encoders, or the candidates' and their closed-form
        rates (numba's threads)."""
        t0 = time.perf_counter()
        model, rng, d = self.model, self.rng, len(self.domain)
        if self.encoders == "basis-pursuit":
            M = max(int(self.candidates) * self.neurons, self.neurons)
            self.cand = model.sample(M, rng)
            self.E = random_encoders(M, d, rng)
            # screening uses closed-form rates: it ranks candidates, the kept ones are measured
            self.A_c = response_matrix(model, self.cand, self.E, self.S, tuning="analytic")
        else:
            self.params = model.sample(self.neurons, rng)
            self.E = random_encoders(self.neurons, d, rng)
        self.t_select += time.perf_counter() - t0

    def select(self) -> None:
        """Step 2b: basis pursuit keeps `neurons` of the candidates (one core; the coordinate
        descent releases the GIL)."""
        if self.encoders != "basis-pursuit":
            return
        t0 = time.perf_counter()
        keep, _ = basis_pursuit_select(self.A_c, self.Y, self.neurons)
        self.params = {k: v[keep].copy() for k, v in self.cand.items()}
        self.E = self.E[keep].copy()
        del self.A_c, self.cand
        self.t_select += time.perf_counter() - t0

    def tune(self) -> None:
        """Step 3: the response matrix on the mesh (numba's threads)."""
        t0 = time.perf_counter()
        self.seeds = self.rng.integers(0, 2**62, size=2)
        self.A = response_matrix(self.model, self.params, self.E, self.S, tuning=self.tuning,
                                 seed=int(self.seeds[0]), **self.tk)
        self.t_tune = time.perf_counter() - t0

    def solve(self) -> None:
        """Step 4: the ridge and the decoders (one core; LAPACK releases the GIL)."""
        self.reg_errs = None
        if self.reg is None:
            self.reg, self.reg_errs = choose_reg(self.A, self.Y, rng=self.rng,
                                                 noise_t_avg=self.noise_t_avg,
                                                 noise_mode=self.noise_mode)
        self.dec = LstsqL2(reg=self.reg)(self.A, self.Y)

    def score(self) -> CompiledPool:
        """Step 5: the held-out error at random points inside the domain, rates measured the
        same way (numba's threads); the built pool."""
        t0 = time.perf_counter()
        S_test = self.rng.uniform(-1.0, 1.0, size=(self.n_test, len(self.domain)))
        A_test = response_matrix(self.model, self.params, self.E, S_test, tuning=self.tuning,
                                 seed=int(self.seeds[1]), **self.tk)
        t_test = time.perf_counter() - t0
        A, dec, fr = self.A, self.dec, self.fr
        err = decode_error_pct(A_test @ dec, self.f(self._raw(S_test)), fr)
        info = {
            "reg": float(self.reg),
            "reg_validation": None if self.reg_errs is None else [float(e) for e in self.reg_errs],
            "silent": int(np.sum(~np.any(A > 0, axis=0))),
            "encoders": self.encoders,
            "tuning": self.tuning,
            "n_test": int(self.n_test),
            "time_select_s": self.t_select,
            "time_tuning_s": self.t_tune,
            "time_test_s": t_test,
            "train_error": [float(e) for e in decode_error_pct(A @ dec, self.Y, fr)],
        }
        return CompiledPool(domain=self.domain, lo=self.lo, hi=self.hi, outputs=self.outputs,
                            functions=tuple(str(e) for e in self.exprs), function_ranges=fr,
                            encoders=self.E, neuron=self.neuron, neuron_config=self.model.config(),
                            params=self.params, decoders=dec, mesh=self.S, rates=A,
                            decode_error=err, info=info)


def _build_pools(builds: list[_PoolBuild], workers: int,
                 progress: Callable[[int, int], None] | None = None) -> list[CompiledPool]:
    """Run the steps of every build, one step for a group of pools at a time.

    The steps on numba's threads (draw, tune, score) run one pool after another on this thread;
    the one-core steps (select, solve: a fifth of a one-thread Neurobot build) run `workers`
    pools at once, so the other cores are not idle there. Draw and select go a group of pools at a time whose
    candidates' rates (8 MB a pool for 1024 candidates on 1000 points, dropped after the
    selection) fit in `SELECT_GROUP_BYTES` (FR3 has 135 pools). Each pool's arithmetic is the
    same either way.
    """
    from concurrent.futures import ThreadPoolExecutor
    from threadpoolctl import threadpool_limits

    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")

    def each(group, step, threads=False):
        if threads and workers > 1 and len(group) > 1:
            with ThreadPoolExecutor(min(workers, len(group))) as ex:
                list(ex.map(step, group))
        else:
            for b in group:
                step(b)

    # The matrices here are small (<= 1000 x 1024): multithreaded BLAS only adds thread
    # hand-offs, which cost 50x on a loaded machine (cho_factor 256: 3 ms alone, 200 ms
    # contended). The tuning kernel runs on numba's own threads.
    with threadpool_limits(limits=1, user_api="blas"):
        groups, size = [[]], 0
        for b in builds:
            if groups[-1] and size + b.select_bytes > SELECT_GROUP_BYTES:
                groups.append([])
                size = 0
            groups[-1].append(b)
            size += b.select_bytes
        for group in groups:
            each(group, _PoolBuild.draw)
            each(group, _PoolBuild.select, threads=True)
        each(builds, _PoolBuild.tune)
        each(builds, _PoolBuild.solve, threads=True)
        out = []
        for b in builds:
            out.append(b.score())
            if progress is not None:
                progress(len(out), len(builds))
    return out


def compile_pool(pool, **kwargs) -> CompiledPool:
    """Build one pool; the steps are those of `compile_controller`."""
    return _build_pools([_PoolBuild(pool, **kwargs)], workers=1)[0]


def compile_controller(factorization, neurons: int = 256, neuron: str = "qif",
                       encoders: str = "basis-pursuit", tuning: str = "measured", seed: int = 0,
                       n_mesh: int = 10, *, reg: float | None = None, candidates: int = 4,
                       n_test: int = 300, neuron_config: dict | None = None,
                       tuning_dt: float = DEFAULT_DT, t_settle: float = DEFAULT_SETTLE,
                       t_window: float = DEFAULT_WINDOW, input_mode: str = "deterministic",
                       noise_t_avg: float | None = DEFAULT_NOISE_T_AVG,
                       noise_mode: str = "probabilistic", workers: int | None = None,
                       progress: Callable[[int, int], None] | None = None) -> CompiledController:
    """Compile every pool of `factorization` into spiking neurons.

    Steps, per pool, in order (each pool draws from its own stream, seeded by (seed, pool)):
      1. Scale the pool's inputs to [-1, 1] by their ranges; lay an n_mesh^d mesh over the cube
         and evaluate the sub-functions there (the regression targets).
      2. Draw the neurons' mismatch (gains/biases for LIF; bias, synaptic weights and time
         constants for the Neurogrid QIF) and their encoders: `random` unit vectors, or
         `basis-pursuit`, which draws `candidates` * neurons candidates, ranks them with a
         group lasso on their closed-form rates and keeps the best `neurons`.
      3. Measure the response matrix A on the mesh (`measured`: spiking neurons driven through
         the encoder-FPGA spike path, settle then count; `analytic`: closed-form rates).
      4. Choose the ridge `reg` (fraction of the max rate) by 5-fold validation on the mesh,
         scoring held-out error plus the spike noise the decoders would inject through the
         decoder FPGA (`noise_mode`) over `noise_t_avg` seconds (None: static error only),
         unless given, and solve the L2 decoders on A.
      5. Score: measure the rates at n_test random points inside the domain the same way and
         report the RMSE of each decoded sub-function as a % of its range.
    Each step runs for every pool before the next; the one-core steps (basis pursuit, step 4)
    run `workers` pools at once (default: numba's thread count, the cores the measurement
    uses). The result is the same bits for any `workers`.
    """
    if not factorization.pools:
        raise ValueError("the factorization has no pools")
    t0 = time.perf_counter()
    tk = {}
    if tuning == "measured":
        # input_mode is the encoder FPGA's; a current-fed model (LIF) ignores it
        tk = {"dt": tuning_dt, "t_settle": t_settle, "t_window": t_window, "input_mode": input_mode}
    builds = [_PoolBuild(pool, neurons=neurons, neuron=neuron, encoders=encoders, tuning=tuning,
                         rng=np.random.default_rng([int(seed), i]), n_mesh=n_mesh, reg=reg,
                         candidates=candidates, n_test=n_test, neuron_config=neuron_config,
                         tuning_kwargs=tk, noise_t_avg=noise_t_avg, noise_mode=noise_mode)
              for i, pool in enumerate(factorization.pools)]
    pools = _build_pools(builds, numba.get_num_threads() if workers is None else int(workers),
                         progress)
    settings = {
        "neurons": int(neurons), "neuron": neuron, "encoders": encoders, "tuning": tuning,
        "n_mesh": int(n_mesh), "reg": reg, "candidates": int(candidates), "n_test": int(n_test),
        "neuron_config": neuron_config or {}, "tuning_dt": tuning_dt, "t_settle": t_settle,
        "t_window": t_window, "input_mode": input_mode,
        "noise_t_avg": noise_t_avg, "noise_mode": noise_mode,
        "max_dim": int(getattr(factorization, "max_dim", 0) or 0),
    }
    return CompiledController(
        robot=str(factorization.robot), inputs=tuple(factorization.inputs),
        outputs=tuple(factorization.outputs), pools=pools, settings=settings, seed=int(seed),
        version=spikeosc.__version__, build_time_s=time.perf_counter() - t0,
        signals=tuple(getattr(factorization, "signals", ())),
    )


def build_neurobot(neurons: int = 256, neuron: str = "qif", encoders: str = "basis-pursuit",
                   tuning: str = "measured", seed: int = 0, **kwargs) -> CompiledController:
    """Factor the built-in Neurobot (paper ranges) and compile it."""
    from spikeosc.factor import factor_robot
    from spikeosc.robots import RobotModel

    fac = factor_robot(RobotModel.builtin("neurobot"))
    return compile_controller(fac, neurons=neurons, neuron=neuron, encoders=encoders,
                              tuning=tuning, seed=seed, **kwargs)


__all__ = ["compile_controller", "compile_pool", "build_neurobot", "decode_error_pct"]

