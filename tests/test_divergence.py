"""Runs that leave what the robot can do are stopped, flagged and exit 1; lost sensor readings
are counted per reading and, past a bound, stop the run (real MuJoCo, real console script)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from spikeosc.control.osc import AnalyticalController, Gains
from spikeosc.control.trajectory import ReachConfig
from spikeosc.experiments.io import to_json
from spikeosc.experiments.reach import run_reach
from spikeosc.sim.loop import MAX_FAULT_RUN
from spikeosc.sim.plant import PlantConfig
from conftest import COLD_COMPILE_S

SCRIPT = Path(sys.executable).with_name("spikeosc")


def spikeosc(*args):
    cmd = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "spikeosc"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=COLD_COMPILE_S)


def test_all_readings_lost_stops_within_the_bound(tmp_path):
    out = tmp_path / "blind"
    r = spikeosc("reach", "--reaches", "1", "--sensor-fault-rate", "1", "--out", out, "--json")
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines[-1].startswith("error: the run was stopped at t = ") and "unreadable" in lines[-1]
    doc = json.loads((out / "metrics.json").read_text())  # strict JSON, written up to the stop
    m = doc["metrics"]
    assert m["diverged"] is True and m["diverged_at_s"] <= (MAX_FAULT_RUN + 2) * 1e-3
    assert m["sensor_fault_reading_fraction"] == 1.0
    assert np.load(out / "log.npz")["q"].shape[0] == round(m["diverged_at_s"] * 1000)


def test_some_readings_lost_are_counted_and_the_run_completes(neurobot):
    res = run_reach(neurobot, AnalyticalController(neurobot), "analytical", 0,
                    reach=ReachConfig(n_reaches=1), plant=PlantConfig(sensor_fault_rate=0.05))
    m = res.metrics
    assert not m["diverged"]
    # 5 % of readings per joint: about 14 % of steps have at least one of 3 joints missing
    assert 0.04 < m["sensor_fault_reading_fraction"] < 0.06
    assert 0.11 < m["sensor_fault_fraction"] < 0.17
    assert np.all(m["rmse_m"] < 0.03)


def test_an_unstable_controller_is_stopped_and_flagged(neurobot):
    # A task stiffness far beyond what the 1 kHz loop can hold: the arm diverges.
    res = run_reach(neurobot, AnalyticalController(neurobot), "analytical", 0,
                    reach=ReachConfig(n_reaches=1), plant=PlantConfig.ideal(),
                    gains=Gains(kp=(2e6,) * 3, kv=(-50.0,) * 3, force_limit=1e6))
    m = res.metrics
    assert m["diverged"] is True and m["diverged_at_s"] < 6.0
    assert any(w in m["diverged_reason"] for w in ("range", "moves at", "from its target", "unstable", "non-finite"))
    # What is written is strict JSON: the reaches never reached are null with a reason, not NaN.
    def no_constants(name):
        raise AssertionError(f"{name} in the metrics JSON")

    json.loads(to_json(res.metrics), parse_constant=no_constants)


def test_draw_stops_when_blind_too(tmp_path):
    out = tmp_path / "draw"
    r = spikeosc("draw", "--controller", "analytical", "--duration", "2", "--sensor-fault-rate", "1",
                 "--out", out, "--json")
    assert r.returncode == 1 and "unreadable" in r.stderr and "Traceback" not in r.stderr
    assert (out / "metrics.json").is_file() and (out / "log.npz").is_file()
    bad = spikeosc("draw", "--sensor-fault-rate", "2", "--out", tmp_path / "d2")
    assert bad.returncode == 2 and "not a probability" in bad.stderr
