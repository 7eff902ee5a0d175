"""Health monitor: each flag set and cleared by a crafted input, edge events, config."""

from __future__ import annotations

import dataclasses
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml

from flightsw import health as H
from flightsw.health import (
    HealthConfig,
    HealthInputs,
    HealthMonitor,
    UnmetCounter,
    collect_inputs,
    flag_name,
    flag_names,
    load_health_config,
)
from src_common.config import ConfigError, config_dir

OK_TASKS = {"nav_input": "ok", "controller": "ok", "telemetry": "ok"}


def monitor(**kw) -> HealthMonitor:
    base = HealthConfig(source="test", max_slips_per_update=0, max_overruns_per_update=0,
                        max_unmet_fraction=0.05, history=64)
    return HealthMonitor(dataclasses.replace(base, **kw))


def quiet(**kw) -> HealthInputs:
    return HealthInputs(**{"task_health": OK_TASKS, **kw})


def test_flag_constants_are_distinct_bits_named_in_order():
    flags = [getattr(H, n.upper()) for n in H.FLAG_NAMES]
    assert flags == [1 << i for i in range(len(flags))]
    assert H.ALL_FLAGS < 2**32  # a uint32 word
    assert flag_name(H.SIM_LINK) == "sim_link"
    assert flag_names(H.TASK_STALE | H.ALLOC_UNMET) == ["task_stale", "alloc_unmet"]
    with pytest.raises(ValueError):
        flag_name(H.SLIPS | H.OVERRUNS)


# Each case: (flag, inputs of a second that sets it, what the detail says). The
# first update is at t=1 from a quiet start; counters are totals since start.
CASES = [
    (H.TASK_STALE, dict(task_health={**OK_TASKS, "telemetry": "stale"}), "stale: telemetry"),
    (H.TASK_STALE, dict(task_health={**OK_TASKS, "telemetry": "never_ran"}),
     "never ran: telemetry"),
    (H.TASK_FAULT, dict(task_health={**OK_TASKS, "controller": "isolated"}),
     "isolated: controller"),
    (H.TASK_FAULT, dict(task_health={**OK_TASKS, "telemetry": "restarting"}),
     "restarting: telemetry"),
    (H.TASK_UNBOUND, dict(task_health={**OK_TASKS, "telemetry": "unbound"}),
     "unbound: telemetry"),
    (H.CHAIN_FAULT, dict(chain_ok=False), "control chain down"),
    (H.NAV_DROPOUT, dict(nav_phase=1, nav_status="stale", nav_dropouts=1), "nav coast (stale)"),
    (H.NAV_DROPOUT, dict(nav_dropouts=3), "3 dropout(s)"),  # over again by the update
    (H.NAV_OUT_OF_ENVELOPE, dict(nav_out_of_envelope=7, nav_envelope=("mach",)),
     "7 nav sample(s) outside the envelope"),
    (H.SLIPS, dict(slips=1), "1 slip(s)"),
    (H.OVERRUNS, dict(overruns={"controller": 2, "telemetry": 0}), "controller 2"),
    (H.SIM_LINK, dict(link_up=False, link_losses=1), "simulator link down"),
    (H.SIM_LINK, dict(link_up=True, link_losses=1), "lost 1 time(s)"),  # lost and back
    (H.ALLOC_UNMET, dict(control_ticks=100, unmet_ticks=6), "6.0 % of 100 ticks"),
]


@pytest.mark.parametrize("flag, bad, detail", CASES)
def test_each_flag_set_and_cleared_by_a_crafted_input(flag, bad, detail):
    m = monitor()
    assert m.update(0.0, quiet()) == 0 and m.last_events == ()
    word = m.update(1.0, quiet(**bad))
    assert word == flag, flag_names(word)
    (ev,) = m.last_events
    assert (ev.t, ev.flag, ev.set) == (1.0, flag, True) and detail in ev.detail
    assert detail in m.details[flag]
    # the next second is quiet again: counters stay where they were (totals)
    counters = {k: v for k, v in bad.items() if k not in ("task_health", "chain_ok",
                                                          "nav_phase", "nav_status",
                                                          "link_up")}
    word = m.update(2.0, quiet(**counters, **({"link_up": True} if "link_up" in bad else {})))
    assert word == 0
    (ev,) = m.last_events
    assert (ev.t, ev.flag, ev.set) == (2.0, flag, False)
    assert [e.set for e in m.events] == [True, False]


def test_events_only_on_edges():
    m = monitor()
    stale = quiet(task_health={**OK_TASKS, "telemetry": "stale"})
    m.update(1.0, stale)
    assert len(m.last_events) == 1
    for k in range(2, 6):  # still stale: the word holds, no new event
        assert m.update(float(k), stale) == H.TASK_STALE
        assert m.last_events == ()
    # another flag joins: one event for it, none for the one already set
    m.update(6.0, dataclasses.replace(stale, chain_ok=False))
    assert [(e.flag, e.set) for e in m.last_events] == [(H.CHAIN_FAULT, True)]
    m.update(7.0, quiet())
    assert {(e.flag, e.set) for e in m.last_events} == {(H.TASK_STALE, False),
                                                        (H.CHAIN_FAULT, False)}
    assert len(m.events) == 4 and m.updates == 7


def test_counters_are_judged_per_interval():
    m = monitor(max_slips_per_update=2)
    assert m.update(1.0, quiet(slips=2)) == 0  # 2 in the first second: at the limit
    assert m.update(2.0, quiet(slips=5)) == H.SLIPS  # 3 more
    assert "3 slip(s) in 1.0 s (limit 2)" in m.details[H.SLIPS]
    assert m.update(3.0, quiet(slips=7)) == 0  # 2 more
    # a counter that restarted from zero (a re-created executive) counts from zero
    assert m.update(4.0, quiet(slips=3)) == H.SLIPS


def test_unmet_fraction_threshold_and_no_ticks():
    m = monitor(max_unmet_fraction=0.05)
    assert m.update(1.0, quiet(control_ticks=100, unmet_ticks=5)) == 0  # 5 %: not above
    assert m.update(2.0, quiet(control_ticks=200, unmet_ticks=11)) == H.ALLOC_UNMET  # 6 %
    assert m.update(3.0, quiet(control_ticks=200, unmet_ticks=11)) == 0  # no ticks: nothing


def test_nav_timeout_and_dropout_together_and_before_any_nav():
    m = monitor()
    w = m.update(1.0, quiet(nav_phase=2, nav_status="no_data", nav_ever_good=False))
    assert w == H.NAV_DROPOUT | H.NAV_TIMEOUT
    assert m.details[H.NAV_TIMEOUT] == "no good nav sample yet"
    w = m.update(2.0, quiet(nav_phase=2, nav_status="stale", nav_dropout_s=0.31,
                            nav_dropouts=1))
    assert w == H.NAV_DROPOUT | H.NAV_TIMEOUT and "0.31 s" in m.details[H.NAV_TIMEOUT]
    assert m.last_events == ()
    w = m.update(3.0, quiet(nav_dropouts=1))
    assert w == 0 and len(m.last_events) == 2


def test_no_link_means_no_link_flag():
    m = monitor()
    assert m.update(1.0, quiet(link_up=None, link_losses=None)) == 0


def test_history_is_bounded():
    m = monitor(history=3)
    for k in range(10):
        m.update(float(k), quiet(chain_ok=bool(k % 2)))
    assert len(m.events) == 3 and m.events[-1].t == 9.0


def test_unmet_counter_counts_and_does_not_allocate():
    c = UnmetCounter()
    here = str(Path(__file__).resolve().parents[2] / "flightsw" / "health.py")
    tracemalloc.start()
    try:
        for k in range(900):  # both counts past the small-int cache
            c.add(k % 3 == 0)
        before = tracemalloc.take_snapshot()
        for k in range(3000):
            c.add(k % 3 == 0)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    flt = [tracemalloc.Filter(True, here)]
    diff = after.filter_traces(flt).compare_to(before.filter_traces(flt), "lineno")
    assert sum(d.size_diff for d in diff) == 0, diff[:3]
    assert (c.ticks, c.unmet) == (3900, 1300)


# --------------------------------------------------------------------------- live objects


def test_collect_inputs_from_an_executive_a_gate_and_a_link():
    from flightsw.executive import Executive, parse_executive_config
    from flightsw.hal.base import Hal
    from flightsw.navgate import NavGate, NavPhase

    class Lockstep(Hal):
        def __init__(self):
            super().__init__(lockstep=True)
            self.t = 0.0
            self.perf = 0.0
            self.link_ok = True
            self.link_losses = 0

        def time_s(self):
            return self.t

        def sleep_until(self, t):
            self.t = max(self.t, t)

        def perf_counter(self):
            return self.perf

        def _emit(self, u5):
            pass

    chain = ("nav_input", "controller")
    exe_cfg = parse_executive_config({
        "base_rate_hz": 100.0, "jitter": {"bin_us": 10.0, "bins": 10},
        "exec_hist": {"min_us": 1.0, "max_us": 1.0e6, "bins": 10},
        "health": {"rate_hz": 1.0, "stale_periods": 3},
        "groups": {"control": {"rate_hz": 100.0, "chain": True},
                   "telemetry": {"rate_hz": 10.0, "mode": "inline"}},
        "tasks": {**{n: {"group": "control", "order": i, "budget_us": 100.0}
                     for i, n in enumerate(chain)},
                  "telemetry": {"group": "telemetry", "budget_us": 100.0},
                  "logger": {"group": "telemetry", "order": 1, "budget_us": 100.0}},
    }, "test.yaml")
    hal = Lockstep()
    exe = Executive(hal, exe_cfg)
    unmet = UnmetCounter()

    def controller(t):
        if t >= 0.5:
            hal.perf += 1e-3  # 1 ms against a 100 us budget
        unmet.add(t >= 0.9)

    def telemetry(t):
        raise RuntimeError("telemetry broke")

    exe.bind("nav_input", lambda t: None)
    exe.bind("controller", controller)
    exe.bind("telemetry", telemetry)  # "logger" stays unbound
    gate = NavGate()
    gate.check(None, 0.0, False, float("inf"))
    exe.run(max_ticks=100)
    hal.link_ok = False
    hal.link_losses = 1
    inp = collect_inputs(exe, gate, hal, unmet)
    assert inp.task_health == {"nav_input": "ok", "controller": "ok", "telemetry": "isolated",
                               "logger": "unbound"}
    assert inp.overruns["controller"] == 50 and inp.chain_ok and inp.slips == 0
    assert inp.nav_phase == NavPhase.TIMEOUT and not inp.nav_ever_good
    assert (inp.link_up, inp.link_losses) == (False, 1)
    assert (inp.control_ticks, inp.unmet_ticks) == (100, 10)
    m = monitor()
    word = m.update(1.0, inp)
    assert flag_names(word) == ["task_fault", "task_unbound", "nav_dropout", "nav_timeout",
                                "overruns", "sim_link", "alloc_unmet"]
    # a HAL without a simulator link (hardware) reports none
    assert collect_inputs(hal=object()).link_up is None


# --------------------------------------------------------------------------- config


def test_default_config_loads():
    c = load_health_config()
    assert c.source.endswith("vehicle.yaml") and 0 < c.max_unmet_fraction < 1


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.pop("health"), "health"),
    (lambda d: d["health"].pop("max_unmet_fraction"), "health.max_unmet_fraction"),
    (lambda d: d["health"].update(max_unmet_fraction=1.5), "health.max_unmet_fraction"),
    (lambda d: d["health"].update(max_slips_per_update=-1), "health.max_slips_per_update"),
    (lambda d: d["health"].update(max_overruns_per_update=0.5),
     "health.max_overruns_per_update"),
    (lambda d: d["health"].update(history=0), "health.history"),
    (lambda d: d["health"].update(slips=3), "health.slips"),
])
def test_config_errors_name_file_and_key(tmp_path, edit, key):
    data = yaml.safe_load((config_dir() / "vehicle.yaml").read_text())
    edit(data)
    p = tmp_path / "vehicle.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_health_config(p)
    assert exc.value.key == key and exc.value.path == str(p) and str(p) in str(exc.value)


def test_word_fits_uint32():
    m = monitor()
    w = m.update(1.0, quiet(chain_ok=False, slips=3, link_up=False, link_losses=2,
                            control_ticks=10, unmet_ticks=10))
    assert np.uint32(w) == w
