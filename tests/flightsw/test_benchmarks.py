"""The benchmark scripts run and print their JSON keys (functional only: no timing asserted)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "benchmarks" /
                                                  f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _json(capsys, mod, argv):
    assert mod.main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_control_tick_json_keys(capsys):
    r = _json(capsys, _load("control_tick"),
              ["--json", "--seconds", "0.5", "--repeat", "1", "--arch", "lq-alloc"])
    for k in ("mean_us", "p50_us", "p99_us", "max_us"):
        assert r[k] > 0.0
    assert set(r["archs"]["lq-alloc"]["stages"]) == {
        "nav_input", "commander", "guidance", "controller", "allocator", "controller_update",
        "actuator_output"}
    assert r["archs"]["lq-alloc"]["flight_log_drain"]["max_us"] > 0.0


def test_scenarios_quick_table(capsys):
    mod = _load("scenarios")
    r = _json(capsys, mod, ["--json", "--quick", "--duration", "0.5"])
    assert len(r["rows"]) == len(mod.QUICK)
    for row in r["rows"]:
        assert row["status"] in ("ok", "departed") or row["status"].startswith("diverged")
        assert "max_alt_error_m" in row and "thesis" in row
    md = mod.table(r["rows"])
    assert md.splitlines()[0].startswith("| scenario |") and md.count("\n") == len(r["rows"]) + 1


def test_diverged_flight_is_reported_with_its_time():
    mod = _load("scenarios")
    rows = [{"scenario": "hold", "arch": "lq-alloc", "actuators": "realistic",
             "turbulence": "moderate", "thesis": "", "status": "diverged at t = 15.94 s",
             "max_alt_error_m": 5e31, "mean_abs_alt_error_m": 1e28, "rms_alt_error_m": 1e30,
             "max_path_error_m": 1e32, "settling_time_s": 15.9, "limit_violations": 0,
             "max_thrust_N": 2558.0}]
    assert "diverged at t = 15.94 s" in mod.table(rows)


@pytest.mark.slow
def test_sitl_lockstep_json_keys(capsys):
    r = _json(capsys, _load("sitl_lockstep"), ["--json", "--duration", "1"])
    assert r["ticks"] >= 99 and r["realtime_factor"] > 0.0
    for k in ("fsw_tasks_us", "exchange_us", "server_step_us", "udp_roundtrip_us",
              "executive_hal_us"):
        assert k in r
    assert r["server"]["steps"] >= r["ticks"] - 1  # the first tick is at t0: no step


@pytest.mark.slow
def test_sitl_realtime_json_keys(capsys):
    r = _json(capsys, _load("sitl_realtime"), ["--json", "--duration", "0.5", "--probe", "0.1"])
    for k in ("slips", "jitter_us", "chain_p99_us", "overruns", "tasks"):
        assert k in r
    assert set(r["jitter_us"]) == {"p50", "p99", "max"}
    assert r["ticks"] > 0


def test_seed_sweep_counts_passes_departures_and_targets(monkeypatch):
    mod = _load("scenarios")

    def fake(case):
        name, start, seed = case
        planned = 60.0 if name == "hold" else 170.0
        # seed 0 passes, 1 misses the max target, 2 departs (stopped early)
        mx = {0: 1.5, 1: 2.5, 2: 40.0}[seed]
        return {"scenario": name, "start": start, "seed": seed,
                "flown_s": planned if seed != 2 else 5.0, "planned_s": planned,
                "max_alt_error_m": mx, "mean_abs_alt_error_m": 0.4,
                "limit_violations": 0, "max_flap_from_trim_deg": 0.0}

    monkeypatch.setattr(mod, "fly_seed", fake)
    rows = mod.sweep(3, 1)
    assert len(rows) == len(mod.TARGETS) * len(mod.STARTS)
    hold = [r for r in rows if r["scenario"] == "hold"][0]
    assert hold["passed"] == 1 and hold["failed_seeds"] == [1, 2] and hold["departed"] == 1
    assert hold["worst_max_m"] == 2.5  # of the flights flown to the end
    desc = [r for r in rows if r["scenario"] == "descent-2.7"][0]
    assert desc["passed"] == 2 and desc["failed_seeds"] == [2]  # 2.5 m < 3 m
    md = mod.sweep_table(rows)
    assert md.count("\n") == len(rows) + 1 and "| hold | rest |" in md
