"""Closed-loop scenarios flown in-process, deterministically (issue 4).

A scenario (``config/scenarios/NAME.yaml``) names a mission, the flight
condition the gains are scheduled around, and how to score the flight. The
loop is the flight software's control chain run against the simulator in the
same process, in lockstep: nav input -> guidance -> controller -> allocator ->
actuator output -> one simulator step, at the simulator's dt.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.control.schedule import ARCHS, GainSchedule, start_flap
from sim.model import TURBULENCE_STARTS
from src_common.config import (
    ConfigError,
    Section,
    config_dir,
    load_airframe,
    load_yaml,
    resolve_config,
)
from src_common.state import NAV_ACT, NAV_ALPHA, NAV_ALT, NAV_T, NAV_THRUST, NAV_X

DEG = math.pi / 180.0
TURBULENCE = ("none", "light", "moderate", "severe")


@dataclass
class Scenario:
    name: str
    source: str
    description: str
    mission: str
    airframe: str
    dt: float
    duration_s: float
    weights: dict[str, str]
    schedule_alts: np.ndarray
    schedule_machs: np.ndarray
    wind_ned: np.ndarray
    settle_from_s: float
    settle_band_deg: float
    steady_window_s: float
    thesis: dict = field(default_factory=dict)
    # how the Dryden filters start (sim.model.TURBULENCE_STARTS): at rest, as
    # the thesis' Simulink blocks, unless the scenario says otherwise
    turbulence_start: str = "rest"


def scenario_names() -> list[str]:
    return sorted(p.stem for p in (config_dir() / "scenarios").glob("*.yaml")
                  if load_yaml(p).get("kind") == "closed-loop")


def load_scenario(name_or_path: str) -> Scenario:
    path = resolve_config(name_or_path, "scenarios")
    root = Section(load_yaml(path), path)
    if root.str("kind", "") != "closed-loop":
        raise ConfigError(path, "kind", "not a closed-loop scenario ('kind: closed-loop')")
    w = root.section("weights")
    weights = {a: w.str(a) for a in ARCHS}
    sch = root.section("schedule")
    met = root.section("metrics", required=False)
    return Scenario(
        name=root.str("name"),
        source=str(path),
        description=root.str("description", ""),
        mission=root.str("mission"),
        airframe=root.str("airframe", "default"),
        dt=root.float("dt_s", 0.01, positive=True),
        duration_s=root.float("duration_s", positive=True),
        weights=weights,
        schedule_alts=np.asarray(sch.data.get("alt_m", [5000.0]), float),
        schedule_machs=np.asarray(sch.data.get("mach", [0.437]), float),
        wind_ned=root.vector("wind_ned_mps", 3, [0.0, 0.0, 0.0]),
        settle_from_s=met.float("settle_from_s", 0.0, min=0.0),
        settle_band_deg=met.float("settle_band_deg", 1.0, positive=True),
        steady_window_s=met.float("steady_window_s", 10.0, positive=True),
        thesis=dict(root.data.get("thesis", {}) or {}),
        turbulence_start=root.str("turbulence_start", "rest", choices=TURBULENCE_STARTS),
    )


# --------------------------------------------------------------------------- schedules


def _cache_dir() -> Path:
    """The schedule cache (:func:`flightsw.control.artifact.cache_dir`)."""
    from flightsw.control.artifact import cache_dir

    return cache_dir()


def schedule_for(airframe, arch: str, weights_name: str, alts, machs,
                 dt: float | None = None, actuators: str = "realistic") -> GainSchedule:
    """The gain schedule, from the cache when its key (every design input) is unchanged.

    See :func:`flightsw.control.artifact.schedule_for` and docs/schedule.md.
    """
    from flightsw.control.artifact import schedule_for as cached_schedule

    return cached_schedule(airframe, arch, weights_name, alts, machs, dt, actuators)


# --------------------------------------------------------------------------- run


def start_state(af, sched: GainSchedule, mission):
    """Level trim at the mission's start, with the schedule's flap pitch trim.

    Returns ``(trim, x0)``: the trim (its ``u0``, ``thrust``) and the 12-state
    placed at the mission's start position and heading. The flap is the
    designed pitch trim (zero unless the weights schedule one). ``af`` is
    anything :func:`sim.trim.trim` takes: the airframe, or a simulator whose
    model is perturbed (the trim of the model flown).
    """
    from sim.trim import trim

    start = mission.start
    tr = trim(af, start["altitude_m"], tas=mission.airspeed, flap=start_flap(sched, mission))
    xs = tr.x0.copy()
    xs[0] = start.get("north_m", 0.0)
    xs[1] = start.get("east_m", 0.0)
    xs[8] = start.get("heading_deg", 0.0) * DEG
    return tr, xs


def default_stuck_time(mission) -> float:
    """Start of the mission's first turn or descent leg, s (else of its second leg, else 0)."""
    for leg, t0 in zip(mission.legs, mission.leg_start_s, strict=False):
        if leg.kind in ("turn", "descent"):
            return float(t0)
    return float(mission.leg_start_s[1]) if len(mission.leg_start_s) > 1 else 0.0


def leg_at(mission, t: float) -> tuple[int, float, float]:
    """``(leg index, start s, end s)`` of the leg flown at mission time ``t``."""
    starts = list(mission.leg_start_s) + [mission.duration_s]
    k = 0
    for j in range(len(mission.legs)):
        if starts[j] <= t + 1e-9:
            k = j
    return k, float(starts[k]), float(starts[k + 1])


class _ScaledTurbulence:
    """A Dryden generator whose gust is scaled by ``k`` (``fly(turbulence_scale=k)``)."""

    def __init__(self, inner: Any, k: float):
        self.inner = inner
        self.k = float(k)
        self._gust = np.zeros(3)

    def step(self, h_m: float, airspeed_mps: float) -> np.ndarray:
        np.multiply(self.inner.step(h_m, airspeed_mps), self.k, out=self._gust)
        return self._gust

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def fly(scn: Scenario, arch: str = "lq-alloc", actuators: str = "realistic",
        turbulence: str = "none", seed: int = 0, duration_s: float | None = None,
        record: bool = True, resolve: bool = False,
        turbulence_start: str | None = None,
        stuck: tuple[str, float | None] | None = None,
        stop_at_leg_end: bool = False, *, factors: Any = None,
        nav_noise: dict[str, float] | np.ndarray | None = None, nav_delay_s: float = 0.0,
        nav_seed: int | None = None, nav_noise_tau_s: dict[str, float] | None = None,
        turbulence_scale: float = 1.0,
        hal_wrap: Callable[[Any], Any] | None = None) -> dict:
    """Fly one scenario; returns ``{"metrics": ..., "log": ...}``.

    The flight software is the vehicle application (:mod:`flightsw.vehicle`)
    run by the executive on the in-process HAL: the same tick path as SITL
    and the hardware. ``resolve`` turns on the online re-design (lockstep:
    applied at a deterministic time, so the run stays reproducible).
    ``turbulence_start`` overrides the scenario's (``"stationary"`` or
    ``"rest"``).

    ``stuck = (surface, T)``: the simulator sticks the surface (rudder,
    elevon_left, elevon_right, flap) at its position at time ``T`` s (None:
    the start of the mission's first turn or descent leg,
    :func:`default_stuck_time`); the flight software is not told and finds it
    from the surface feedback (:mod:`flightsw.control.stuck`). The metrics
    get a ``stuck`` entry: the surface, when it stuck and where, when the
    flight software detected it, and the metrics of the leg it stuck in
    (:func:`leg_metrics`); ``lost_control`` when the bank left its reference by
    more than the mission's bank limit, ``leg_completed`` when the leg (or the
    flight, if shorter) was flown to its end, neither departed nor out of
    control. ``stop_at_leg_end`` ends the flight with that leg.

    Model and sensor dispersions (campaigns, :mod:`flightsw.campaign`):

    ``factors``
        ``sim.perturb.ModelFactors`` for the simulator (the model flown; the
        gain schedule stays the nominal design). The flight starts from the
        trim of the perturbed model (metrics ``start_trim_ok``).
    ``nav_noise``, ``nav_delay_s``, ``nav_seed``
        White noise and a delay on the nav input, in the in-process HAL
        (:class:`flightsw.hal.inproc.InprocHal`); the noise's generator is
        seeded with ``nav_seed`` (default: ``seed``); ``nav_noise_tau_s`` makes
        the named channels' noise correlated in time (Gauss-Markov, the HAL's
        ``nav_noise_tau_s``).
    ``turbulence_scale``
        The Dryden gust of ``turbulence`` times this factor (every sigma scaled,
        the scale lengths kept): an intensity between or beyond the standard's
        levels. Only with the filters starting at rest (``turbulence_start``
        ``"rest"``), where it is exact from the first step.
    ``hal_wrap``
        ``hal_wrap(hal)`` returns the HAL the flight software runs on (e.g. one
        that inserts a gain or a delay at the actuator inputs); the simulator's
        own HAL still steps the simulator and reports its faults.

    With all of them at their defaults the flight is bit-identical to one
    without them.
    """
    from flightsw.executive import Executive, load_executive_config
    from flightsw.hal.config import load_sitl_config
    from flightsw.hal.inproc import InprocHal
    from flightsw.vehicle import FlightApp, VehicleSpec
    from sim.model import Simulator

    if arch not in ARCHS:
        raise ValueError(f"--arch must be one of {ARCHS}")
    if stuck is not None and arch != "lq-alloc":
        raise ValueError(f"--stuck: only lq-alloc re-allocates around a stuck surface, not "
                         f"{arch}")
    if turbulence not in TURBULENCE:
        raise ValueError(f"--turbulence must be one of {TURBULENCE}")
    tstart = scn.turbulence_start if turbulence_start is None else turbulence_start
    if tstart not in TURBULENCE_STARTS:
        raise ValueError(f"--turbulence-start must be one of {TURBULENCE_STARTS}")
    if not (math.isfinite(turbulence_scale) and turbulence_scale > 0):
        raise ValueError(f"turbulence scale must be a finite number > 0, got "
                         f"{turbulence_scale!r}")
    if turbulence_scale != 1.0 and tstart != "rest":
        raise ValueError("a turbulence scale needs the Dryden filters at rest at the start "
                         "(turbulence_start 'rest')")
    ecfg = load_executive_config()
    if abs(ecfg.period_s - scn.dt) > 1e-12:
        raise ConfigError(scn.source, "dt_s", f"the executive runs at {ecfg.period_s} s "
                          f"({ecfg.source}); a scenario flies at the same step")
    af = load_airframe(scn.airframe)
    sched = schedule_for(af, arch, scn.weights[arch], scn.schedule_alts, scn.schedule_machs,
                         scn.dt, actuators)
    spec = VehicleSpec(airframe=scn.airframe, arch=arch, weights=scn.weights[arch],
                       actuators=actuators, schedule_alts=tuple(scn.schedule_alts),
                       schedule_machs=tuple(scn.schedule_machs), mission=scn.mission,
                       resolve=resolve)
    extra = {} if factors is None else {"factors": factors}
    sim = Simulator(af, dt=scn.dt, turbulence=turbulence, seed=seed, wind_ned=scn.wind_ned,
                    actuator_mode=actuators, force_input=(arch == "thesis-force"),
                    turbulence_start=tstart, **extra)
    sim_hal = InprocHal(sim, load_sitl_config().limits, nav_noise=nav_noise,
                        nav_delay_s=nav_delay_s, noise_seed=seed if nav_seed is None else nav_seed,
                        nav_noise_tau_s=nav_noise_tau_s)
    hal = sim_hal if hal_wrap is None else hal_wrap(sim_hal)
    app = FlightApp(hal, spec, schedule=sched)
    tr, xs = start_state(af if factors is None else sim, sched, app.mission)
    sim.reset(x0=xs, u0=tr.u0, thrust0=tr.thrust)
    if turbulence_scale != 1.0 and sim._turb is not None:
        # from rest the first gust is drawn by the first step: scaled from the start
        sim._turb = _ScaledTurbulence(sim._turb, turbulence_scale)
    sim_hal.sync()
    exe = Executive(hal, ecfg)
    app.bind(exe)
    res = app.engage()  # through the commander: mission mode from the first tick
    if not res.accepted:
        raise ConfigError(scn.source, "mission", f"arming refused at the scenario's start: "
                          f"{res.reason}")
    T = scn.duration_s if duration_s is None else duration_s
    stuck_info = None
    if stuck is not None:
        name, t_stick = stuck
        t_stick = default_stuck_time(app.mission) if t_stick is None else float(t_stick)
        sim_hal.stick_surface(name, t_stick)
        leg, t_leg0, t_leg1 = leg_at(app.mission, t_stick)
        stuck_info = {"surface": name, "at_s": t_stick, "leg": leg,
                      "leg_kind": app.mission.legs[leg].kind, "leg_start_s": t_leg0,
                      "leg_end_s": t_leg1}
        if stop_at_leg_end:
            T = min(T, t_leg1)
    n = int(round(T / scn.dt))
    # The record of tick k holds the nav the chain used (before the step its
    # command makes); the surfaces, thrust and alpha that command produced are
    # in the nav of tick k + 1: one tick more than the scenario's steps.
    log_t = np.zeros(n)
    log_x = np.zeros((n, 12))
    log_ref = np.zeros((n, 12))
    log_surf = np.zeros((n, 4))
    log_thrust = np.zeros(n)
    log_unmet = np.zeros((n, 6))
    log_alpha = np.zeros(n)
    log_sat = np.zeros(n, dtype=bool)
    log_flap = np.zeros(n)  # flap command minus its scheduled trim (the secondary use)
    nav = sim.nav  # what the simulator did (the chain's own nav is in the record)
    # views made once: the simulator's nav and the app's record are filled in place
    nav_surf = nav[NAV_ACT][:4]
    rec = app.rec  # the tick's record, as published
    r_nav = rec["nav"]
    r_x = r_nav[NAV_X]
    r_ref, r_unmet, r_sat = rec["x_ref"], rec["unmet"], rec["saturated"]
    r_cmd, r_trim = rec["u_cmd"], rec["u_trim"]
    flap = arch != "thesis-force"
    isfinite = math.isfinite
    exe.start()
    for k in range(n + 1):
        exe.tick()
        if k > 0:
            log_surf[k - 1] = nav_surf
            log_thrust[k - 1] = nav[NAV_THRUST]
            log_alpha[k - 1] = nav[NAV_ALPHA]
            # departed: the state diverged, or the HAL latched its outputs at
            # failsafe (a non-finite command: the chain diverged first). A
            # finite sum has only finite terms; else each is checked (an
            # overflowing sum of finite values is not a departure)
            if ((not isfinite(nav.sum()) and not np.all(np.isfinite(nav)))
                    or nav[NAV_ALT] < 0 or hal.faulted or sim_hal.faulted):
                n = k
                break
        if k == n:
            break
        log_t[k] = r_nav[NAV_T]
        log_x[k] = r_x
        log_ref[k] = r_ref
        log_unmet[k] = r_unmet
        log_sat[k] = r_sat
        if flap:
            log_flap[k] = r_cmd[3] - r_trim[3]
    exe.shutdown()
    app.close()
    log = {"t": log_t[:n], "x": log_x[:n], "ref": log_ref[:n], "surfaces": log_surf[:n],
           "thrust": log_thrust[:n], "unmet": log_unmet[:n], "alpha": log_alpha[:n],
           "saturated": log_sat[:n], "flap_from_trim": log_flap[:n]}
    # the servos' rate limit is the flown simulator's: a campaign's actuator_rate
    # factor makes the physical servo faster or slower than the nominal airframe's
    rate_scale = 1.0 if factors is None else float(factors.actuator_rate)
    metrics = score(scn, af, log, arch, rate_scale=rate_scale)
    metrics["departed"] = bool(n < int(round(T / scn.dt)))
    if stuck_info is not None:
        chain = app.chain
        i = ("rudder", "elevon_left", "elevon_right", "flap").index(stuck_info["surface"])
        pos = sim.stuck_position[i] if sim.stuck[i] else math.nan
        t_det = chain.stuck_t if chain.stuck_mask & (1 << i) else math.nan
        t0 = stuck_info["at_s"]
        t1 = min(stuck_info["leg_end_s"], float(n * scn.dt))
        lm = leg_metrics(af, log, t0, t1, scn.dt, rate_scale=rate_scale)
        # in the air but not under control: banked off the reference by more than
        # the mission's bank limit
        lost = bool(lm and lm["max_bank_error_deg"] > app.mission.limits.max_bank_rad / DEG)
        stuck_info.update({
            "position_deg": float(pos / DEG),
            "detected": bool(chain.stuck_mask & (1 << i)),
            "detected_at_s": float(t_det),
            "detection_delay_s": float(t_det - t0),
            "reason": chain.stuck_reason,
            "departed": metrics["departed"],
            "lost_control": lost,
            # flown to the end of the leg (or of the flight, if that is earlier), under control
            "leg_completed": bool(not metrics["departed"] and not lost
                                  and n * scn.dt >= min(stuck_info["leg_end_s"], T)
                                  - 0.5 * scn.dt),
            "leg_metrics": lm,
        })
        metrics["stuck"] = stuck_info
    metrics.update({"scenario": scn.name, "arch": arch, "actuators": actuators,
                    "turbulence": turbulence, "turbulence_start": tstart, "seed": seed,
                    "duration_s": float(n * scn.dt),
                    "airframe": af.name,
                    "schedule_max_closed_loop_real": float(np.max(sched.max_cl_real)),
                    "online_redesigns": (app.chain.resolver.designs if app.chain.resolver
                                         else 0),
                    "executive": {"ticks": exe.ticks, "slips": exe.slips,
                                  "chain_faults": exe.chain_faults}})
    if factors is not None:
        metrics["start_trim_ok"] = bool(tr.success)
    if turbulence_scale != 1.0:
        metrics["turbulence_scale"] = float(turbulence_scale)
    if nav_noise is not None or nav_delay_s:
        metrics["nav_delay_steps"] = sim_hal.nav_delay_steps
    return {"metrics": metrics, "log": log if record else None}


def leg_metrics(af, log: dict, t0: float, t1: float, dt: float,
                rate_scale: float = 1.0) -> dict:
    """Metrics of the flight between times ``t0`` and ``t1`` (a leg, or its rest).

    ``max_path_error_m`` (horizontal distance to the reference),
    ``max_cross_track_m``, ``max_alt_error_m``, ``max_bank_error_deg``,
    ``time_at_limit_s`` (a surface within 0.01 deg of its stop or at its rate
    limit), ``limit_violations``, ``max_surface_deg`` (rudder and elevons),
    ``flap_range_deg``, ``saturated_fraction`` (the allocator left demand
    unmet), over the ticks in ``[t0, t1)``. ``rate_scale``: the flown servos'
    rate limit over the airframe's (a model perturbation's ``actuator_rate``).
    """
    t = log["t"]
    sel = (t >= t0 - 0.5 * dt) & (t < t1 - 0.5 * dt)
    if not sel.any():
        return {}
    x, ref, surf = log["x"][sel], log["ref"][sel], log["surfaces"]
    k = np.nonzero(sel)[0]
    s_prev = surf[np.maximum(k - 1, 0)]
    surf = surf[sel]
    act = af.actuators
    lim = np.array([act.rudder_limit_rad, act.elevon_limit_rad, act.elevon_limit_rad,
                    act.flap_max_rad])
    rate = (surf - s_prev) / dt
    rate_lim = act.rate_limit_rad_s * rate_scale
    at_limit = (np.abs(surf) >= lim - 0.01 * DEG) | (np.abs(rate) >= 0.999 * rate_lim)
    viol = (np.abs(surf) > lim + 1e-9) | (np.abs(rate) > rate_lim * (1 + 1e-6) + 1e-9)
    psi_r = ref[:, 8]
    cross = -np.sin(psi_r) * (x[:, 0] - ref[:, 0]) + np.cos(psi_r) * (x[:, 1] - ref[:, 1])
    return {
        "duration_s": float(sel.sum() * dt),
        "max_path_error_m": float(np.max(np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1]))),
        "max_cross_track_m": float(np.max(np.abs(cross))),
        "max_alt_error_m": float(np.max(np.abs(x[:, 2] - ref[:, 2]))),
        "max_bank_error_deg": float(np.max(np.abs(x[:, 6] - ref[:, 6])) / DEG),
        "time_at_limit_s": float(np.count_nonzero(at_limit.any(axis=1)) * dt),
        "limit_violations": int(np.count_nonzero(viol.any(axis=1))),
        "max_surface_deg": float(np.max(np.abs(surf[:, :3])) / DEG),
        "flap_range_deg": [float(np.min(surf[:, 3]) / DEG), float(np.max(surf[:, 3]) / DEG)],
        "saturated_fraction": (float(np.mean(log["saturated"][sel])) if "saturated" in log
                               else None),
    }


def score(scn: Scenario, af, log: dict, arch: str, rate_scale: float = 1.0) -> dict:
    """The issue's metrics from a flight log.

    ``rate_scale``: the flown servos' rate limit over the airframe's (a
    campaign's ``actuator_rate`` factor): a surface is at or beyond its rate
    limit against the servo that flew, not the nominal one.
    """
    t = log["t"]
    x = log["x"]
    ref = log["ref"]
    dt = scn.dt
    alt_err = -(x[:, 2] - ref[:, 2])
    horiz = np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])
    psi_r = ref[:, 8]
    cross = -np.sin(psi_r) * (x[:, 0] - ref[:, 0]) + np.cos(psi_r) * (x[:, 1] - ref[:, 1])
    att = np.abs(np.vstack([x[:, 6] - ref[:, 6], x[:, 7] - ref[:, 7],
                            (x[:, 8] - ref[:, 8] + np.pi) % (2 * np.pi) - np.pi])).max(axis=0)
    after = t >= scn.settle_from_s
    out_band = np.nonzero(after & (att > scn.settle_band_deg * DEG))[0]
    settling = float(t[out_band[-1]] + dt - scn.settle_from_s) if out_band.size else 0.0
    steady = t >= t[-1] - scn.steady_window_s
    surf = log["surfaces"]
    act = af.actuators
    lim = np.array([act.rudder_limit_rad, act.elevon_limit_rad, act.elevon_limit_rad,
                    act.flap_max_rad])
    rate = np.vstack([np.zeros((1, 4)), np.diff(surf, axis=0) / dt])
    pos_viol = np.abs(surf) > lim + 1e-9
    rate_lim = act.rate_limit_rad_s * rate_scale
    rate_viol = np.abs(rate) > rate_lim * (1 + 1e-6) + 1e-9
    at_limit = (np.abs(surf) >= lim - 0.01 * DEG) | (np.abs(rate) >= 0.999 * rate_lim)
    if arch == "thesis-force":
        pos_viol[:] = False
        rate_viol[:] = False
        at_limit[:] = False
    return {
        "max_alt_error_m": float(np.max(np.abs(alt_err))),
        "mean_abs_alt_error_m": float(np.mean(np.abs(alt_err))),
        "rms_alt_error_m": float(np.sqrt(np.mean(alt_err**2))),
        "steady_alt_error_m": float(np.mean(alt_err[steady])),
        "max_path_error_m": float(np.max(horiz)),
        "max_cross_track_m": float(np.max(np.abs(cross))),
        "settling_time_s": settling,
        "max_attitude_error_deg": float(np.max(att[after]) / DEG) if after.any() else 0.0,
        "limit_violations": int(np.count_nonzero(pos_viol.any(axis=1) | rate_viol.any(axis=1))),
        "time_at_limit_s": float(np.count_nonzero(at_limit.any(axis=1)) * dt),
        "max_thrust_N": float(np.max(log["thrust"])),
        "actuator_travel_deg": {
            n: float(np.sum(np.abs(np.diff(surf[:, i]))) / DEG)
            for i, n in enumerate(("rudder", "elevon_left", "elevon_right", "flap"))
        },
        "max_surface_deg": float(np.max(np.abs(surf[:, :3])) / DEG),
        # the split flap: scheduled pitch trim, and secondary pitch effector
        # under the flap-secondary allocation (config/control/allocation.yaml)
        "flap_range_deg": [float(np.min(surf[:, 3]) / DEG), float(np.max(surf[:, 3]) / DEG)],
        "max_flap_from_trim_deg": float(np.max(np.abs(log["flap_from_trim"])) / DEG),
        "max_surface_rate_deg_s": float(np.max(np.abs(rate[:, :3])) / DEG),
        "saturated_fraction": float(np.mean(log["saturated"])),
        "final_alt_m": float(-x[-1, 2]),
    }
