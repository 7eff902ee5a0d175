"""Executive: rates, ordering, overruns, faults, slips, health, stats (fake HAL clock)."""

from __future__ import annotations

import copy
import json
import threading

import numpy as np
import pytest

from flightsw.executive import Executive, load_executive_config, parse_executive_config
from flightsw.hal.base import Hal
from src_common.config import ConfigError
from src_common.state import N_ACT

CHAIN = ("nav_input", "guidance", "controller", "allocator", "actuator_output")

BASE = {
    "base_rate_hz": 100.0,
    "jitter": {"bin_us": 10.0, "bins": 100},
    "exec_hist": {"min_us": 1.0, "max_us": 1.0e6, "bins": 100},
    "health": {"rate_hz": 10.0, "stale_periods": 3},
    "inline_admission": {"enabled": True, "tick_fraction": 0.8},
    "groups": {
        "control": {"rate_hz": 100.0, "chain": True},
        "telemetry": {"rate_hz": 20.0, "mode": "inline", "offset": 1},
        "health": {"rate_hz": 1.0, "mode": "inline", "offset": 3},
    },
    "tasks": {
        **{n: {"group": "control", "order": i, "budget_us": 1000.0} for i, n in enumerate(CHAIN)},
        "telemetry": {"group": "telemetry", "budget_us": 2000.0, "on_error": "restart",
                      "max_restarts": 2, "restart_delay_s": 0.1},
        "health_report": {"group": "health", "budget_us": 2000.0},
    },
}


def cfg(**changes):
    d = copy.deepcopy(BASE)
    for path, val in changes.items():
        node = d
        keys = path.split("__")
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = val
    return parse_executive_config(d, "test.yaml")


class FakeHal(Hal):
    """Lockstep fake: sleep_until jumps time; perf_counter is scripted.

    Tasks consume execution time with ``burn(s)``; ``late[k]`` makes the
    k-th sleep return that many seconds after its deadline.
    """

    def __init__(self):
        super().__init__(lockstep=True)
        self.t = 0.0
        self.perf = 0.0
        self.late: dict[int, float] = {}
        self.sleeps = 0
        self.emitted: list[np.ndarray] = []

    def time_s(self):
        return self.t

    hold = False

    def sleep_until(self, t):
        if self.hold:
            self.hold = False
            return
        extra = self.late.get(self.sleeps, 0.0)
        self.sleeps += 1
        self.t = max(self.t, t) + extra

    def perf_counter(self):
        self.perf += 1e-6  # every reading costs a microsecond
        return self.perf

    def burn(self, s):
        self.perf += s

    def _emit(self, u5):
        self.emitted.append(u5.copy())


class Recorder:
    def __init__(self, exe, hal):
        self.calls: list[tuple[str, float]] = []
        self.hal = hal
        self.u = np.full(N_ACT, 0.05)
        for name in exe.tasks:
            exe.bind(name, self._fn(name), reset=self._reset(name))
        self.resets: list[str] = []

    def _fn(self, name):
        def fn(t):
            self.calls.append((name, t))
            if name == "actuator_output":
                self.hal.write_actuators(self.u)
        return fn

    def _reset(self, name):
        return lambda: self.resets.append(name)

    def times(self, name):
        return [t for n, t in self.calls if n == name]


def make(config=None):
    hal = FakeHal()
    exe = Executive(hal, config or cfg())
    return hal, exe, Recorder(exe, hal)


def test_default_config_loads():
    c = load_executive_config()
    assert c.base_rate_hz > 0
    # the vehicle's chain: the commander applies mode changes right after nav input
    assert [t.name for t in c.tasks if t.group == "control"] == [
        "nav_input", "commander", "guidance", "controller", "allocator", "controller_update",
        "actuator_output"]


def test_rates_and_chain_order_in_lockstep():
    hal, exe, rec = make()
    hal.arm()
    stats = exe.run(duration_s=2.0)
    assert stats["ticks"] == 200
    assert len(rec.times("nav_input")) == 200
    assert len(rec.times("telemetry")) == 40
    assert len(rec.times("health_report")) == 2
    # Fixed order inside each tick, chain before the low-rate groups.
    first = [n for n, t in rec.calls if t == rec.times("telemetry")[0]]
    assert first == [*CHAIN, "telemetry"]
    # Absolute deadlines: t_k = k / 100 exactly as computed from the grid.
    assert rec.times("guidance")[150] == pytest.approx(1.5, abs=1e-12)
    assert stats["slips"] == 0
    assert stats["jitter_us"]["max"] == 0.0
    assert stats["tasks"]["controller"]["overruns"] == 0
    assert np.allclose(hal.emitted[5], 0.05)


def test_injected_overrun_counted_chain_keeps_rate():
    hal, exe, rec = make(cfg(tasks__telemetry__overrun_limit=3,
                             tasks__telemetry__on_error="isolate"))
    n = {"g": 0}

    def slow_guidance(t):
        n["g"] += 1
        if n["g"] == 10:
            hal.burn(5e-3)  # 5x its 1 ms budget, once

    def slow_telemetry(t):
        hal.burn(10e-3)  # always over its 2 ms budget

    exe.bind("guidance", slow_guidance)
    exe.bind("telemetry", slow_telemetry)
    hal.arm()
    stats = exe.run(duration_s=1.0)
    g = stats["tasks"]["guidance"]
    assert g["overruns"] == 1 and g["errors"] == 0
    assert g["max_us"] >= 5000.0
    tel = stats["tasks"]["telemetry"]
    assert tel["overruns"] == 3 and tel["state"] == "isolated"
    assert exe.health()["telemetry"] == "isolated"
    assert len(rec.times("controller")) == 100  # the chain never missed a tick
    assert stats["chain_ok"] and hal.failsafe_count == 0


def test_exception_in_low_rate_task_isolated_and_restarted():
    hal, exe, rec = make()
    fails = {"n": 0}

    def flaky(t):
        if fails["n"] < 1:
            fails["n"] += 1
            raise RuntimeError("telemetry link broke")
        rec.calls.append(("telemetry", t))

    resets = []
    exe.bind("telemetry", flaky, reset=lambda: resets.append(1))
    hal.arm()
    stats = exe.run(duration_s=1.0)
    tel = stats["tasks"]["telemetry"]
    assert tel["errors"] == 1 and tel["restarts"] == 1 and tel["state"] == "ok"
    assert "RuntimeError" in tel["last_error"]
    assert resets == [1]
    # Restarted 0.1 s after the failure at t = 0.01: later runs go on at 20 Hz.
    assert rec.times("telemetry")[0] == pytest.approx(0.11)
    assert len(rec.times("controller")) == 100
    assert hal.failsafe_count == 0
    kinds = [e["kind"] for e in stats["events"]]
    assert kinds[0] == "error" and "restart" in kinds


def test_exception_in_chain_goes_to_failsafe():
    hal, exe, rec = make()
    n = {"c": 0}

    def bad_controller(t):
        n["c"] += 1
        if n["c"] == 20:
            raise FloatingPointError("gain schedule lookup")

    exe.bind("controller", bad_controller)
    hal.arm()
    stats = exe.run(duration_s=1.0)
    assert stats["tasks"]["controller"]["errors"] == 1
    assert stats["tasks"]["controller"]["state"] == "isolated"
    assert stats["chain_faults"] == 1 and not stats["chain_ok"]
    assert hal.in_failsafe and hal.failsafe_reason.startswith("controller")
    assert np.array_equal(hal.outputs, hal.limits.failsafe)
    # The chain stopped after the fault; the rest of the loop went on.
    assert len(rec.times("allocator")) == 19
    assert stats["ticks"] == 100
    assert len(rec.times("telemetry")) == 20
    assert np.array_equal(hal.emitted[-1], hal.limits.failsafe)


def test_slips_counted_dropped_no_catch_up_burst():
    hal, exe, rec = make()
    hal.late = {50: 0.035}  # the 51st wait returns 3.5 periods late
    hal.arm()
    stats = exe.run(duration_s=1.0)
    assert stats["slips"] == 3
    ts = np.array(rec.times("nav_input"))
    assert len(ts) == 100 - 3
    gaps = np.diff(ts)
    # Never two chain runs closer than one period: no burst of catch-up ticks.
    assert gaps.min() == pytest.approx(0.01)
    assert np.isclose(gaps, 0.04).sum() == 1
    # Still on the original grid after the slip (no drift).
    assert ts[-1] == pytest.approx(0.99)
    assert stats["jitter_us"]["max"] == pytest.approx(5000.0, rel=1e-6)


def test_unbound_and_hung_tasks_detected():
    c = cfg(groups__telemetry__mode="thread")
    hal, exe, rec = make(c)
    release = threading.Event()
    entered = threading.Event()

    runs = {"n": 0}

    def hang(t):
        runs["n"] += 1
        if runs["n"] >= 2:  # the first run completes, the second never returns
            entered.set()
            release.wait(10.0)

    exe.bind("telemetry", hang)
    exe.tasks["health_report"].state = "unbound"  # as if never bound
    exe.tasks["health_report"].fn = None
    hal.arm()
    try:
        exe.start()
        task = exe.tasks["telemetry"]
        for _ in range(1000):  # bounded: until the first run has checked in
            exe.tick()
            if task.last_ok_tick >= 0:
                break
            threading.Event().wait(0.001)
        assert task.last_ok_tick >= 0
        n0 = len(rec.times("actuator_output"))
        for _ in range(200):
            exe.tick()
        assert entered.wait(5.0)
        health = exe.health()
    finally:
        release.set()
        exe.shutdown()
    assert health["telemetry"] == "stale"
    assert health["health_report"] == "unbound"
    assert health["controller"] == "ok"
    assert exe.stats()["group_skips"]["telemetry"] > 0
    assert len(rec.times("actuator_output")) == n0 + 200  # the hung task delayed nothing
    assert any(e["kind"] == "health" and e["task"] == "telemetry" for e in exe.events)


def test_unbound_chain_task_is_failsafe_from_start():
    hal = FakeHal()
    exe = Executive(hal, cfg())
    for name in CHAIN[:-1]:
        exe.bind(name, lambda t: None)
    hal.arm()
    stats = exe.run(max_ticks=10)
    assert not stats["chain_ok"] and hal.in_failsafe
    assert stats["tasks"]["actuator_output"]["health"] == "unbound"


def test_reset_reinitialises_and_reanchors():
    hal, exe, rec = make()

    def nav(t):
        rec.calls.append(("nav_input", t))
        if len(rec.times("nav_input")) == 31:
            # The simulator is reset under us: time back to 0; like the SITL
            # HAL, the next sleep_until returns at once.
            hal.t = 0.0
            hal.reset_count += 1
            hal.hold = True

    exe.bind("nav_input", nav)
    hal.arm()
    stats = exe.run(max_ticks=60)
    assert stats["resets"] == 1
    assert sorted(rec.resets) == sorted(set(exe.tasks) - {"nav_input"})  # rebound: no hook
    ts = rec.times("nav_input")
    assert ts[30] == pytest.approx(0.30) and ts[31] == 0.0 and ts[32] == pytest.approx(0.01)
    assert stats["slips"] == 0
    assert stats["sim_time_s"] == pytest.approx(0.30 + 0.28)


def test_stats_json_contract(tmp_path):
    hal, exe, rec = make()
    hal.arm()
    out = tmp_path / "stats.json"
    exe.run(duration_s=0.3, stats_json=out)
    s = json.loads(out.read_text())
    for key in ("tasks", "slips", "jitter_us", "ticks", "sim_time_s", "wall_time_s"):
        assert key in s
    for key in ("mean_us", "p99_us", "max_us", "overruns", "errors"):
        assert key in s["tasks"]["controller"]
    assert set(s["jitter_us"]) >= {"p50", "p99", "max"}
    assert s["ticks"] == 30 and s["sim_time_s"] == pytest.approx(0.29)
    assert s["tasks"]["controller"]["p99_us"] <= s["tasks"]["controller"]["max_us"]
    # the end of a run is not a disarm: the outputs stay commanded
    assert hal.armed and not hal.in_failsafe
    assert s["failsafe"] is False and s["failsafe_reason"] is None and s["armed"] is True


@pytest.mark.parametrize("change, key", [
    ({"groups__telemetry__rate_hz": 30.0}, "groups.telemetry.rate_hz"),
    ({"tasks__guidance__order": 0}, "tasks.guidance.order"),
    ({"tasks__telemetry__group": "nope"}, "tasks.telemetry.group"),
    ({"tasks__controller__budget_us": -1.0}, "tasks.controller.budget_us"),
    ({"groups__control__chain": False}, "groups"),
])
def test_config_errors_name_the_key(change, key):
    with pytest.raises(ConfigError) as ei:
        cfg(**change)
    assert ei.value.key == key and ei.value.path == "test.yaml"


def test_an_optional_task_left_unbound_is_disabled_not_reported():
    from flightsw.executive import DISABLED

    c = load_executive_config()
    spec = {t.name: t for t in c.tasks}
    assert spec["link"].optional and not spec["telemetry"].optional
    hal = FakeHal()
    exe = Executive(hal, c)
    for name in spec:
        if name not in ("link", "telemetry"):
            exe.bind(name, lambda t: None)
    hal.arm()
    exe.run(max_ticks=500)
    health = exe.health()
    assert health["link"] == DISABLED and exe.tasks["link"].last_ok_tick == -1
    assert health["telemetry"] == "unbound"


@pytest.mark.parametrize("lockstep", [False, True])
def test_switch_interval_set_for_a_real_time_run_and_restored(lockstep):
    import sys

    before = sys.getswitchinterval()
    hal = FakeHal()
    hal.lockstep = lockstep
    exe = Executive(hal, cfg(gil_switch_interval_us=500.0))
    Recorder(exe, hal)
    seen = []
    exe.bind("telemetry", lambda t: seen.append(sys.getswitchinterval()))
    exe.run(max_ticks=20)
    assert seen and all(v == pytest.approx(5e-4 if not lockstep else before) for v in seen)
    assert sys.getswitchinterval() == before
    assert load_executive_config().switch_interval_s == pytest.approx(5e-4)
