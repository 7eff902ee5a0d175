"""Pre-arm checks: each check on its own, the report, and an arm refused for each alone."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from flightsw.commander import Commander, Mode, load_commander_config
from flightsw.control.schedule import GainSchedule
from flightsw.guidance import load_mission
from flightsw.navgate import Envelope
from flightsw.prearm import (
    CHECK_NAMES,
    check_in_envelope,
    check_mission_valid,
    check_nav_valid,
    check_outputs_present,
    check_schedule_loaded,
    load_prearm_config,
    parse_prearm_config,
    run_prearm,
)
from src_common.config import ConfigError, config_dir
from src_common.state import N_NAV, NAV_ALPHA, NAV_ALT, NAV_MACH, NAV_X, PHI

D = math.pi / 180.0
ALTS = [4000.0, 5000.0, 6000.0]
MACHS = [0.40, 0.45, 0.50]
LIMITS = Envelope(mach_min=0.08, mach_max=0.7, altitude_min_m=10.0,
                  altitude_max_m=12000.0, alpha_min_rad=-2 * D, alpha_max_rad=20 * D,
                  bank_max_rad=60 * D, source="test")


def schedule(cl: np.ndarray | None = None, alts=ALTS, machs=MACHS) -> GainSchedule:
    na, nm = len(alts), len(machs)
    cl = -np.ones((na, nm)) if cl is None else cl
    # K[i, j] is the one-hot of node (i, j): lookup() then returns the blend weights
    K = np.zeros((na, nm, 1, na * nm))
    for i in range(na):
        for j in range(nm):
            K[i, j, 0, i * nm + j] = 1.0
    return GainSchedule(
        arch="lq-alloc", alts=np.array(alts), machs=np.array(machs), K=K,
        x_trim=np.zeros((na, nm, 12)), u_trim=np.zeros((na, nm, 5)),
        tau_trim=np.zeros((na, nm, 6)), B_act=np.zeros((na, nm, 6, 4)),
        vt=np.zeros((na, nm)), states=(), inputs=(), integrators=(), max_cl_real=cl)


def blend_nodes(s: GainSchedule, alt: float, mach: float) -> set[tuple[int, int]]:
    K = np.zeros((1, s.K.shape[-1]))
    s.lookup(alt, mach, K, np.zeros(12), np.zeros(5), np.zeros(6), np.zeros((6, 4)))
    nm = len(s.machs)
    return {(int(k) // nm, int(k) % nm) for k in np.flatnonzero(K[0] > 0)}


def good_nav() -> np.ndarray:
    nav = np.zeros(N_NAV)
    nav[NAV_MACH], nav[NAV_ALT], nav[NAV_ALPHA] = 0.45, 5000.0, 3.0 * D
    nav[NAV_X][PHI] = 10 * D
    return nav


# ------------------------------------------------------------------ nav


def test_nav_valid():
    nav = good_nav()
    assert check_nav_valid(True, nav, 0.02, 0.1).ok
    assert check_nav_valid(True, nav, 0.1, 0.1).ok  # at the limit
    c = check_nav_valid(False, nav, 0.0, 0.1)
    assert (c.name, c.ok, c.detail) == ("nav_valid", False, "nav input not valid")
    c = check_nav_valid(True, nav, 0.25, 0.1)
    assert not c.ok and c.detail == "nav 0.25 s old (limit 0.1 s)"
    assert not check_nav_valid(True, nav, math.inf, 0.1).ok
    assert not check_nav_valid(True, nav, math.nan, 0.1).ok
    # thrust and the surface positions may be unmeasured (an INS does not see them)
    nav[19] = nav[20] = math.nan
    assert check_nav_valid(True, nav, 0.0, 0.1).ok
    nav[7] = math.nan
    c = check_nav_valid(True, nav, 0.0, 0.1)
    assert not c.ok and c.detail == "nav not finite at index 7 (phi)"


# ------------------------------------------------------------------ schedule


def test_schedule_missing_or_without_stability_data():
    assert check_schedule_loaded(None, 5000, 0.45).detail == "no gain schedule loaded"
    s = schedule(cl=np.zeros(0))
    c = check_schedule_loaded(s, 5000, 0.45)
    assert not c.ok and "no closed-loop stability data" in c.detail


def test_schedule_must_cover_the_flight_condition():
    s = schedule()
    assert check_schedule_loaded(s, 4000.0, 0.40).ok and check_schedule_loaded(s, 6000, 0.5).ok
    c = check_schedule_loaded(s, 3999.0, 0.45)
    assert not c.ok and c.detail == "altitude 3999 m outside the schedule's 4000..6000 m"
    c = check_schedule_loaded(s, 5000.0, 0.51)
    assert not c.ok and c.detail == "Mach 0.510 outside the schedule's 0.400..0.500"
    assert not check_schedule_loaded(s, math.nan, 0.45).ok


@pytest.mark.parametrize("alt, mach", [
    (4500.0, 0.42), (5000.0, 0.45), (5000.0, 0.47), (5500.0, 0.45), (6000.0, 0.5),
    (4000.0, 0.4), (5999.0, 0.499),
])
def test_stability_is_judged_on_the_nodes_the_gains_blend(alt, mach):
    s = schedule()
    nodes = blend_nodes(s, alt, mach)  # from GainSchedule.lookup itself
    for i in range(3):
        for j in range(3):
            cl = -np.ones((3, 3))
            cl[i, j] = 0.3
            c = check_schedule_loaded(schedule(cl), alt, mach)
            assert c.ok == ((i, j) not in nodes), (i, j, c)
            if not c.ok:
                assert c.detail == (f"closed loop not stable at the design point "
                                    f"{ALTS[i]:.0f} m, Mach {MACHS[j]:.3f}: "
                                    "max real part 0.3 1/s (limit 0)")


def test_stability_limit_and_nan():
    cl = np.full((3, 3), -0.05)
    assert check_schedule_loaded(schedule(cl), 5000, 0.45, max_cl_real=0.0).ok
    assert not check_schedule_loaded(schedule(cl), 5000, 0.45, max_cl_real=-0.1).ok
    cl[1, 1] = math.nan
    assert not check_schedule_loaded(schedule(cl), 5000, 0.45).ok


# ------------------------------------------------------------------ outputs, mission


def test_outputs_present():
    assert check_outputs_present(True).ok
    assert check_outputs_present(False).detail == "no actuator outputs"
    c = check_outputs_present(True, faulted=True, fault_reason="output error")
    assert not c.ok and c.detail == "outputs latched at failsafe (output error)"
    assert check_outputs_present(True, output_errors=2).detail == "2 output error(s)"


def test_mission_valid():
    m = load_mission("default")
    c = check_mission_valid(m)
    assert c.ok and f"{len(m.legs)} legs" in c.detail
    assert check_mission_valid(None).detail == "no mission loaded"
    c = check_mission_valid(None, "missions/x.yaml: key 'legs': missing")
    assert c.detail == "mission invalid: missions/x.yaml: key 'legs': missing"
    assert not check_mission_valid(SimpleNamespace(legs=(), duration_s=10.0)).ok
    assert not check_mission_valid(SimpleNamespace(legs=(1,), duration_s=math.nan)).ok


# ------------------------------------------------------------------ envelope


@pytest.mark.parametrize("mach, alt, alpha_deg, bank_deg, ok, word", [
    (0.45, 5000, 3, 0, True, ""),
    (0.08, 10, -2, 60, True, ""), (0.7, 12000, 20, -60, True, ""),
    (0.079, 5000, 3, 0, False, "Mach"), (0.701, 5000, 3, 0, False, "Mach"),
    (0.45, 9, 3, 0, False, "altitude"), (0.45, 12001, 3, 0, False, "altitude"),
    (0.45, 5000, -2.1, 0, False, "alpha"), (0.45, 5000, 20.1, 0, False, "alpha"),
    (0.45, 5000, 3, 61, False, "bank"), (0.45, 5000, 3, -61, False, "bank"),
    (math.nan, 5000, 3, 0, False, "unknown"),
])
def test_in_envelope(mach, alt, alpha_deg, bank_deg, ok, word):
    c = check_in_envelope(mach, alt, alpha_deg * D, bank_deg * D, LIMITS)
    assert c.ok == ok and word in c.detail
    assert c.name == "in_envelope"


def test_repo_envelope_is_the_aero_tables_grid():
    cfg = load_prearm_config()
    with np.load(config_dir().parent / "sim" / "data" / "aero_tables.npz") as z:
        mach, alt, alpha = z["mach"], z["alt_m"], z["alpha_deg"]
    env = cfg.envelope
    assert (env.mach_min, env.mach_max) == (mach[0], mach[-1])
    assert (env.altitude_min_m, env.altitude_max_m) == (alt[0], alt[-1])
    assert env.alpha_min_rad == pytest.approx(alpha[0] * D)
    assert env.alpha_max_rad == pytest.approx(alpha[-1] * D)


# ------------------------------------------------------------------ report


def inputs(**over) -> dict:
    kw = dict(nav=good_nav(), nav_valid=True, nav_age_s=0.01, schedule=schedule(),
              outputs_present=True, mission=load_mission("default"))
    kw.update(over)
    return kw


BREAK = {
    "nav_valid": dict(nav_age_s=0.5),
    "schedule_loaded": dict(schedule=None),
    "outputs_present": dict(outputs_present=False),
    "mission_valid": dict(mission=None),
    "in_envelope": dict(nav=np.where(np.arange(N_NAV) == NAV_X.start + PHI, 70 * D, good_nav())),
}


def test_all_good_passes():
    rep = run_prearm(load_prearm_config(), **inputs())
    assert rep.ok and rep.failed_names == () and rep.summary == "pre-arm ok"
    assert tuple(c.name for c in rep) == CHECK_NAMES
    assert rep["in_envelope"].detail == "Mach 0.450, 5000 m, alpha 3.0 deg"


@pytest.mark.parametrize("name", CHECK_NAMES)
def test_each_check_failing_alone_refuses_the_arm_by_name(name):
    rep = run_prearm(load_prearm_config(), **inputs(**BREAK[name]))
    assert not rep.ok and rep.failed_names == (name,)
    com = Commander(load_commander_config())
    r = com.arm(0.0, rep)
    assert not r.accepted and r.reason.startswith(f"pre-arm failed: {name}: ")
    assert r.reason == f"pre-arm failed: {name}: {rep[name].detail}"
    assert com.tick(0.01).mode == Mode.STANDBY


def test_advisory_checks_are_reported_not_blocking():
    data = yaml.safe_load((config_dir() / "vehicle.yaml").read_text())
    data["prearm"]["required"] = [n for n in CHECK_NAMES if n != "mission_valid"]
    cfg = parse_prearm_config(data, "v.yaml")
    rep = run_prearm(cfg, **inputs(mission=None))
    assert rep.ok and rep.failed_names == () and rep.advisory_names == ("mission_valid",)
    assert rep.summary == "pre-arm ok (advisory: mission_valid: no mission loaded)"
    com = Commander(load_commander_config())
    assert com.arm(0.0, rep).reason == "armed: hold"  # no valid mission: hold


def test_a_required_check_that_did_not_run_blocks():
    rep = run_prearm(load_prearm_config(), **inputs())
    partial = type(rep)(rep.checks[1:], rep.required)
    assert not partial.ok and partial.summary == "pre-arm failed: nav_valid: not run"


# ------------------------------------------------------------------ config


def _write(tmp_path, mutate) -> str:
    data = yaml.safe_load((config_dir() / "vehicle.yaml").read_text())
    mutate(data["prearm"])
    p = tmp_path / "vehicle.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


@pytest.mark.parametrize("mutate, key", [
    (lambda s: s.update(required=["nav_valid", "gps_lock"]), "prearm.required[1]"),
    (lambda s: s.update(required="nav_valid"), "prearm.required"),
    (lambda s: s.update(nav_max_age_s=-1), "prearm.nav_max_age_s"),
    (lambda s: s.pop("schedule_max_closed_loop_real_per_s"),
     "prearm.schedule_max_closed_loop_real_per_s"),
    (lambda s: s.update(extra=1), "prearm.extra"),
    (lambda s: s.update(envelope={}), "prearm.envelope"),  # the envelope is top-level
])
def test_config_errors_name_file_and_key(tmp_path, mutate, key):
    p = _write(tmp_path, mutate)
    with pytest.raises(ConfigError) as exc:
        load_prearm_config(p)
    assert exc.value.key == key and p in str(exc.value)


def test_the_envelope_is_the_vehicle_s_one_top_level_section(tmp_path):
    data = yaml.safe_load((config_dir() / "vehicle.yaml").read_text())
    data["envelope"]["bank_max_deg"] = 30.0
    cfg = parse_prearm_config(data, "v.yaml")
    assert cfg.envelope.bank_max_rad == pytest.approx(30 * D)
    data["envelope"]["mach_max"] = 0.01
    with pytest.raises(ConfigError) as exc:
        parse_prearm_config(data, "v.yaml")
    assert exc.value.key == "envelope.mach_max"
    del data["envelope"]
    with pytest.raises(ConfigError) as exc:
        parse_prearm_config(data, "v.yaml")
    assert exc.value.key == "envelope"
