"""Fuzzing the installed `spikeosc` console script (issue 15): bad input, corrupt files, busy and
stale output folders, strict JSON, Ctrl-C. For every case: the exit status (0 ok, 1 ran but
failed, 2 bad input, 130 interrupted), one line on stderr naming the problem (no traceback), and
nothing partial or stale left in --out.

The cases are a table (CASES); they run in parallel subprocesses in one module fixture, since
each pays the CLI's start-up (about a second) and the checks happen before any costly work.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from conftest import COLD_COMPILE_S

SRC = Path(__file__).resolve().parents[1] / "src"
ENV = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
       "COLUMNS": "200", "SPIKEOSC_TRACEBACK": "",
       # where bench looks for Brian2: a path that does not exist, so the "no Brian2 venv" case is
       # the same on a developer's machine that has .venv-brian2 and on a fresh CI clone
       "SPIKEOSC_BRIAN2_VENV": str(Path(tempfile.gettempdir()) / f"spikeosc-no-brian2-{os.getpid()}")}
TINY = ["--neuron", "lif", "--encoders", "random", "--tuning", "analytic"]


def script() -> list[str]:
    """The console script installed next to this Python (what a user runs), else `-m`."""
    exe = Path(sys.executable).with_name("spikeosc")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "spikeosc.cli"]


def run(argv: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """The console script's result; a run past `timeout` is killed and reads as exit -9."""
    try:
        return subprocess.run([*script(), *argv], cwd=cwd, env=ENV, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        def text(b):
            return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")
        return subprocess.CompletedProcess(exc.cmd, -9, text(exc.stdout), text(exc.stderr) + f"\n(killed after {timeout} s)")


def listing(path: Path) -> list[str] | None:
    if not path.exists():
        return None
    if path.is_file():
        return [path.name]
    return sorted(p.relative_to(path).as_posix() for p in path.rglob("*"))


def temps(path: Path) -> list[str]:
    from spikeosc.experiments.io import temp_files

    return [p.name for p in temp_files(path)]


def strict_json(text: str):
    def reject(token):
        raise ValueError(f"non-standard JSON number {token}")

    return json.loads(text, parse_constant=reject)


# ------------------------------------------------------------------------------ files for the cases
def _write_npz(path: Path, d: dict) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **d)
    return path


def _corrupt(good: Path, dest: Path, mutate: Callable[[dict], None]) -> Path:
    with np.load(good, allow_pickle=False) as z:
        d = {k: np.array(z[k]) for k in z.files}
    mutate(d)
    return _write_npz(dest, d)


def _header_set(**fields):
    def mutate(d):
        h = json.loads(bytes(d["header"]).decode())
        h.update(fields)
        d["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    return mutate


def _array_set(key, idx, value):
    def mutate(d):
        a = d[key].copy()
        a[idx] = value
        d[key] = a
    return mutate


def _chain_model(path: Path, joints: int) -> Path:
    """A planar chain of `joints` hinges with motors and an end-effector site."""
    body = '<site name="ee" pos="0 0 0.1"/>'
    for j in reversed(range(joints)):
        body = (f'<body name="l{j}" pos="0 0 0.1"><joint name="j{j}" type="hinge" axis="0 1 0"/>'
                f'<geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.01" mass="0.1"/>{body}</body>')
    motors = "".join(f'<motor joint="j{j}" gear="1"/>' for j in range(joints))
    path.write_text(f'<mujoco><worldbody>{body}</worldbody><actuator>{motors}</actuator></mujoco>')
    return path


@dataclass
class Case:
    id: str
    argv: list[str]          # "{out}" is this case's output path, "{f:NAME}" a prepared file
    code: int
    message: str = ""        # a fragment of the one stderr line
    category: str = ""
    out_kind: str = "new"    # "new": --out must not exist afterwards; "keep": unchanged; "any"
    setup: Callable[[Path, dict], None] | None = None
    lock_out: bool = False   # hold {out}'s lock while the case runs (another run in progress)
    extra: dict = field(default_factory=dict)


def _stale_sweep_run(out: Path, files: dict) -> None:
    runs = out / "sweep" / "runs"
    runs.mkdir(parents=True)
    (runs / "analytical-seed0.json").write_text(json.dumps({
        "key": "analytical-seed0", "controller": "analytical", "neurons_per_pool": None, "seed": 0,
        "rmse_m": [0, 0, 0], "rmse_pct": [0, 0, 0], "per_reach_rmse_m": [[0, 0, 0]] * 3,
        "per_reach_rmse_pct": [[0, 0, 0]] * 3, "settings_hash": "0123456789abcdef",
        "settings": {"reach": {"n_reaches": 3}}}))
    (runs / "analytical-seed0.npz").write_bytes(b"")


def _report(content: str):
    def setup(out: Path, files: dict) -> None:
        out.mkdir(parents=True)
        (out / "report.json").write_text(content)
    return setup


def _other_report(out: Path, files: dict) -> None:
    from spikeosc.experiments.report import REPORT_VERSION, ReproduceConfig
    from spikeosc.experiments.io import to_json

    out.mkdir(parents=True)
    cfg = ReproduceConfig.quick().to_dict()
    cfg["reaches"] = 99
    (out / "report.json").write_text(to_json({"report_version": REPORT_VERSION, "config": cfg, "title": "t",
                                              "sections": {}, "paper_claims": {}, "stages": []}))


def _mkdir(out: Path, files: dict) -> None:
    out.mkdir(parents=True)


CASES = [
    # -- exit status and usage: one line, code 2 (help: 0)
    Case("help", ["--help"], 0, category="exit"),
    Case("unknown-command", ["nope"], 2, "No such command", "exit"),
    Case("unknown-option", ["draw", "--seed-x", "1", "--out", "{out}"], 2, "No such option", "exit"),
    Case("not-an-integer", ["sweep", "--reaches", "abc", "--out", "{out}"], 2, "Invalid value for '--reaches'",
         "exit"),
    # -- seeds >= 0 everywhere
    Case("sweep-seed", ["sweep", "--seeds", "0,-1", "--out", "{out}"], 2, "--seeds -1", "seeds"),
    Case("draw-seed", ["draw", "--seed", "-1", "--out", "{out}"], 2, "--seed -1", "seeds"),
    Case("export-seed", ["export", "{f:good}", "--seed", "-1", "--out", "{out}/net.py"], 2, "--seed -1", "seeds"),
    Case("export-state-seed", ["export", "{f:good}", "--runtime-state-seed", "-2", "--out", "{out}/net.py"], 2,
         "--runtime-state-seed -2", "seeds"),
    Case("build-seed", ["build", "--seed", "-1", "--out", "{out}/c.npz"], 2, "--seed", "seeds"),
    Case("reach-seed", ["reach", "--seed", "-1", "--out", "{out}"], 2, "--seed -1", "seeds"),
    # -- numbers out of range, refused before work
    Case("sweep-neurons-0", ["sweep", "--neurons", "16,0", "--out", "{out}"], 2, "--neurons 0", "range"),
    Case("sweep-neurons-huge", ["sweep", "--neurons", "100000", "--out", "{out}"], 2, "between 1 and 8192",
         "range"),
    Case("sweep-reaches-huge", ["sweep", "--reaches", "1000000", "--out", "{out}"], 2, "between 1 and 1000",
         "range"),
    Case("sweep-reaches-0", ["sweep", "--reaches", "0", "--out", "{out}"], 2, "--reaches 0", "range"),
    Case("sweep-dt", ["sweep", "--dt", "-1e-3", "--out", "{out}"], 2, "--dt", "range"),
    Case("sweep-dt-nan", ["sweep", "--dt", "nan", "--out", "{out}"], 2, "--dt", "range"),
    Case("sweep-filter", ["sweep", "--filter-tau", "inf", "--out", "{out}"], 2, "--filter-tau", "range"),
    Case("sweep-decode", ["sweep", "--decode", "foo", "--out", "{out}"], 2, "--decode 'foo'", "range"),
    Case("sweep-neuron", ["sweep", "--neuron", "izh", "--out", "{out}"], 2, "--neuron 'izh'", "range"),
    Case("draw-speed", ["draw", "--speed", "1000", "--out", "{out}"], 2, "--speed 1000", "range"),
    Case("draw-duration", ["draw", "--duration", "-1", "--out", "{out}"], 2, "--duration", "range"),
    Case("draw-duration-huge", ["draw", "--duration", "1e9", "--out", "{out}"], 2, "at most 600", "range"),
    Case("draw-neurons", ["draw", "--neurons", "0", "--out", "{out}"], 2, "--neurons 0", "range"),
    Case("draw-size", ["draw", "--size", "0", "--out", "{out}"], 2, "--size", "range"),
    Case("draw-decode", ["draw", "--decode", "foo", "--out", "{out}"], 2, "--decode 'foo'", "range"),
    Case("factor-joint-range", ["factor", "--joint-range", "0"], 2, "--joint-range", "range"),
    Case("factor-force-range", ["factor", "--force-range", "nan"], 2, "--force-range", "range"),
    Case("factor-max-dim", ["factor", "--max-dim", "0"], 2, "--max-dim", "range"),
    Case("factor-many-joints", ["factor", "--model", "{f:chain9}"], 2, "9 joints, more than the 7", "range"),
    Case("export-filter", ["export", "{f:good}", "--filter-tau", "-1", "--out", "{out}/net.py"], 2, "--filter-tau",
         "range"),
    Case("export-suffix", ["export", "{f:good}", "--out", "{out}/net.txt"], 2, "must end in .py", "range"),
    Case("export-to", ["export", "{f:good}", "--to", "brian", "--out", "{out}/net.py"], 2, "--to 'brian'", "range"),
    Case("bench-out-file", ["bench", "--out", "{f:plain}"], 2, "is a file", "range"),
    Case("bench-brian2-foo", ["bench", "--brian2", "foo", "--out", "{out}"], 2, "--brian2 'foo'", "range"),
    Case("bench-brian2-no-venv", ["bench", "--brian2", "numpy", "--out", "{out}"], 2, "--setup-peers", "range"),
    Case("bench-only", ["bench", "--only", "gpu", "--out", "{out}"], 2, "--only 'gpu'", "range"),
    Case("bench-only-list", ["bench", "--only", "build,gpu", "--out", "{out}"], 2, "--only 'gpu'", "range"),
    Case("bench-only-empty", ["bench", "--only", ",", "--out", "{out}"], 2, "--only ''", "range"),
    Case("reach-reaches-huge", ["reach", "--reaches", "1000000", "--out", "{out}"], 2, "1000", "range",
         ),
    Case("build-joint-range-0", ["build", "--joint-range", "0", "--out", "{out}/c.npz"], 2, "--joint-range",
         "range"),
    # -- controller files: content validated, one line naming the array
    Case("export-missing-file", ["export", "{out}/none.npz", "--out", "{out}/net.py"], 2, "does not exist",
         "controller"),
    Case("export-not-npz", ["export", "{f:plain}", "--out", "{out}/net.py"], 2, "not a readable compiled",
         "controller"),
    Case("export-inf-encoders", ["export", "{f:inf_enc}", "--out", "{out}/net.py"], 2, "pool0.encoders", "controller"),
    Case("export-huge-decoders", ["export", "{f:huge_dec}", "--out", "{out}/net.py"], 2, "pool1.decoders",
         "controller"),
    Case("export-seed-abc", ["export", "{f:seed_abc}", "--out", "{out}/net.py"], 2, "header seed is 'abc'",
         "controller"),
    Case("draw-nan-param", ["draw", "--controller-file", "{f:nan_param}", "--out", "{out}"], 2,
         "pool0.params.tau_rc", "controller"),
    Case("inspect-nan-param", ["inspect", "{f:nan_param}"], 2, "pool0.params.tau_rc", "controller"),
    # -- resumable folders: other settings refused (reproduce), wrong layouts, busy folders
    Case("reproduce-stale-sweep", ["reproduce", "--quick", "--out", "{out}"], 2, "sweep results made with other "
         "settings", "resume", out_kind="keep", setup=_stale_sweep_run),
    Case("reproduce-other-report", ["reproduce", "--quick", "--out", "{out}"], 2, "report made with other settings "
         "(reaches 99 (this run: 3))", "resume", out_kind="keep", setup=_other_report),
    Case("render-empty-json", ["reproduce", "--render-only", "--out", "{out}"], 2, "not a spikeosc report",
         "resume", out_kind="keep", setup=_report("{}")),
    Case("render-wrong-layout", ["reproduce", "--render-only", "--out", "{out}"], 2, "'sections' is missing",
         "resume", out_kind="keep", setup=_report('{"report_version": 1, "sections": [], "title": "x"}')),
    Case("render-nan", ["reproduce", "--render-only", "--out", "{out}"], 2, "not valid JSON", "resume",
         out_kind="keep", setup=_report('{"report_version": NaN}')),
    Case("render-nothing", ["reproduce", "--render-only", "--out", "{out}"], 2, "no report at", "resume"),
    Case("sweep-busy", ["sweep", "--neurons", "16", "--reaches", "1", *TINY, "--out", "{out}"], 2,
         "is in use by another spikeosc run (pid", "lock", out_kind="keep", setup=_mkdir, lock_out=True),
    Case("draw-busy", ["draw", "--controller", "analytical", "--duration", "2", "--out", "{out}"], 2,
         "is in use by another spikeosc run (pid", "lock", out_kind="keep", setup=_mkdir, lock_out=True),
    Case("reproduce-busy", ["reproduce", "--quick", "--out", "{out}"], 2, "is in use by another spikeosc run",
         "lock", out_kind="keep", setup=_mkdir, lock_out=True),
    Case("reach-busy", ["reach", "--reaches", "1", "--out", "{out}"], 2, "is in use by another spikeosc run",
         "lock", out_kind="keep", setup=_mkdir, lock_out=True),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("fuzz-files")
    good = d / "c16.npz"
    r = run(["build", "--neurons", "16", *TINY, "--quiet", "--out", str(good)], d)
    assert r.returncode == 0, r.stderr
    plain = d / "plain.txt"
    plain.write_text("not a controller\n")
    return {
        "good": good, "plain": plain, "chain9": _chain_model(d / "chain9.xml", 9),
        "inf_enc": _corrupt(good, d / "inf_enc.npz", _array_set("pool0.encoders", (0, 0), np.inf)),
        "huge_dec": _corrupt(good, d / "huge_dec.npz", _array_set("pool1.decoders", (3, 0), 1e300)),
        "nan_param": _corrupt(good, d / "nan_param.npz", _array_set("pool0.params.tau_rc", 0, np.nan)),
        "seed_abc": _corrupt(good, d / "seed_abc.npz", _header_set(seed="abc")),
    }


def _expand(argv: list[str], out: Path, files: dict) -> list[str]:
    res = []
    for a in argv:
        if a.startswith("{f:"):
            a = str(files[a[3:-1]])
        res.append(a.replace("{out}", str(out)))
    return res


@pytest.fixture(scope="module")
def results(files, tmp_path_factory):
    from contextlib import ExitStack

    from spikeosc.experiments.io import output_lock

    root = tmp_path_factory.mktemp("fuzz-cases")
    prepared = {}
    with ExitStack() as stack:
        for c in CASES:
            out = root / c.id / "out"
            out.parent.mkdir()
            if c.setup:
                c.setup(out, files)
            if c.lock_out:
                stack.enter_context(output_lock(out, clean_temps=False))
            prepared[c.id] = (out, listing(out) if c.lock_out is False else [p for p in listing(out) or []
                                                                            if p != ".spikeosc.lock"])
        with ThreadPoolExecutor(max_workers=3) as pool:
            # A check that happens before work answers in a few seconds; 60 s bounds a regression.
            futs = {c.id: pool.submit(run, _expand(c.argv, prepared[c.id][0], files), root / c.id, 60)
                    for c in CASES}
            done = {k: f.result() for k, f in futs.items()}
    return {k: (done[k], *prepared[k]) for k in done}


def _check(c: Case, r: subprocess.CompletedProcess, out: Path, before) -> None:
    err_lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == c.code, f"exit {r.returncode}, expected {c.code}; stderr: {r.stderr[-800:]}"
    assert "Traceback" not in r.stderr + r.stdout
    if c.code != 0:
        assert len(err_lines) == 1, f"expected one line on stderr, got {err_lines}"
        assert err_lines[0].startswith("error: "), err_lines[0]
        assert c.message in err_lines[0], err_lines[0]
    after = listing(out)
    if c.out_kind == "new":
        assert after is None or after == [], f"--out left behind: {after}"
    elif c.out_kind == "keep":
        assert after == before, f"--out changed: {before} -> {after}"
    assert not temps(out.parent)


@pytest.mark.parametrize("case", [pytest.param(c, id=f"{c.category}:{c.id}") for c in CASES])
def test_case(case, results):
    r, out, before = results[case.id]
    _check(case, r, out, before)


def test_bench_installs_nothing_unasked(results):
    # every bench case above ran without --setup-peers: none may have created the venv it looked for
    assert not Path(ENV["SPIKEOSC_BRIAN2_VENV"]).exists()


# ------------------------------------------------------------------------------ runs that do work
def test_strict_json_and_a_clean_folder_after_a_real_run(tmp_path):
    """A drawing run (analytical, 2 s) into a folder a SIGKILLed run left temp files in: exit 0,
    strict JSON on stdout and on disk, the stale temps and the lock file gone."""
    out = tmp_path / "draw"
    out.mkdir()
    for name in (".metrics.json.ab12cd34.json", ".drawing.png.zz_9yy8x.png", ".probe-q1w2e3r4"):
        (out / name).write_bytes(b"half")
    (out / "controller.npz").write_bytes(b"an earlier neural run's")
    r = run(["draw", "--controller", "analytical", "--duration", "2", "--json", "--out", str(out)], tmp_path,
            timeout=COLD_COMPILE_S)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    doc = strict_json(r.stdout)
    assert doc["metrics"]["shape"] == "circle"
    strict_json((out / "metrics.json").read_text())
    names = listing(out)
    assert not temps(out) and ".spikeosc.lock" not in names and "controller.npz" not in names, names


def test_ctrl_c_exits_130_with_one_line_and_no_temp_files(tmp_path):
    out = tmp_path / "sweep"
    p = subprocess.Popen([*script(), "sweep", "--neurons", "16", "--reaches", "1", *TINY, "--out", str(out)],
                         cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # a shell starts background jobs with SIGINT ignored (then Python never
                         # raises KeyboardInterrupt): give the child a terminal's default action
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.monotonic()
        while not (out / ".spikeosc.lock").exists():  # the lock is taken when the work starts
            assert p.poll() is None, p.communicate()
            assert time.monotonic() - t0 < 60
            time.sleep(0.05)
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert lines[-1] == "interrupted" and sum("interrupted" in ln for ln in lines) == 1, lines
    assert not temps(out)
    assert not (out / ".spikeosc.lock").exists()
    assert not (out / "sweep.json").exists()  # the sweep did not finish: no summary that looks whole


# ------------------------------------------------------------------------------ cli.main's mapping
def _raising(exc_factory):
    import typer

    from spikeosc.cli import app

    name = f"fuzz-raise-{id(exc_factory)}"

    @app.command(name, hidden=True)
    def _cmd() -> None:
        raise exc_factory()

    return name


def _mapping_cases():
    import typer

    from spikeosc.cli import RunFailed, UserError
    from spikeosc.experiments.io import OutputError
    from spikeosc.factor import FactorizationError
    from spikeosc.nef.compiled import CompiledFileError
    from spikeosc.runtime.controller import ControllerConfigError

    return [
        ("typer-exit-3", lambda: typer.Exit(3), 3, None),
        ("typer-exit-0", lambda: typer.Exit(0), 0, None),
        ("keyboard-interrupt", KeyboardInterrupt, 130, "interrupted"),
        ("run-failed", lambda: RunFailed("2 stage(s) failed: sweep, draw"), 1, "error: 2 stage(s) failed"),
        ("user-error", lambda: UserError("--x 3 must be 2"), 2, "error: --x 3 must be 2"),
        ("compiled-file", lambda: CompiledFileError("'c.npz': bad"), 2, "error: 'c.npz': bad"),
        ("controller-config", lambda: ControllerConfigError("dt = -1; expected"), 2, "error: dt = -1"),
        ("factorization", lambda: FactorizationError("too wide"), 2, "error: too wide"),
        ("output", lambda: OutputError("out is not writable"), 2, "error: out is not writable"),
        ("disk-full", lambda: OSError(28, "No space left on device", "out/log.npz"), 1,
         "error: No space left on device: out/log.npz"),
        ("memory", MemoryError, 1, "error: out of memory"),
        ("abort", typer.Abort, 1, "aborted"),
        ("bug", lambda: ZeroDivisionError("division by zero"), 1, "error: internal error (ZeroDivisionError"),
    ]


@pytest.mark.parametrize("idx", range(13))
def test_main_maps_exceptions_to_exit_codes(idx, capsys):
    from spikeosc.cli import main

    cid, factory, code, fragment = _mapping_cases()[idx]
    name = _raising(factory)
    assert main([name]) == code, cid
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    if fragment is None:
        assert err == []
    else:
        assert len(err) == 1 and err[0].startswith(fragment), err
