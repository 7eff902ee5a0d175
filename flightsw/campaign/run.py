"""One run of a campaign: its parameters, one flight, its metrics and its verdict.

:func:`fly_run` is what a worker executes (on Ray or in-process for
``--replay``): the run's draws (:func:`flightsw.campaign.sampling.sample`) turned
into the arguments of :func:`flightsw.scenario.fly`, the flight, the flat
metrics of :data:`flightsw.campaign.spec.METRICS` and the campaign's criteria.
The record is plain JSON (non-finite figures are null).

This is launcher code: it reads the wall clock (the run's ``wall_s``) around
the flight, never inside it.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import math
import os
import socket
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from flightsw.campaign.sampling import sample

DEG = math.pi / 180.0
#: the mission flown when a campaign does not name a scenario (the default mission)
DEFAULT_SCENARIO = "mission"
_SCALARS = ("max_alt_error_m", "mean_abs_alt_error_m", "rms_alt_error_m", "steady_alt_error_m",
            "max_path_error_m", "max_cross_track_m", "max_attitude_error_deg",
            "settling_time_s", "limit_violations", "time_at_limit_s", "saturated_fraction",
            "max_surface_deg", "max_surface_rate_deg_s", "max_flap_from_trim_deg",
            "max_thrust_N", "final_alt_m", "departed", "duration_s", "start_trim_ok")


_YAML: dict[str, Any] = {}


@contextlib.contextmanager
def yaml_cache() -> Iterator[None]:
    """Parse each distinct YAML text once per process while a run is set up.

    A flight's set-up reads about twenty config files (config/vehicle.yaml
    several times), most of its cost for a short run with the pure-Python
    parser. Inside this context ``yaml.safe_load`` of a string returns a deep
    copy of the data that text parsed to before (libyaml's parser when the
    installed PyYAML has it; the same constructor, so the same data). Keyed
    by the text itself: an edited file is parsed anew.
    """
    import yaml

    orig = yaml.safe_load
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

    def cached(stream: Any) -> Any:
        if not isinstance(stream, str):
            return orig(stream)
        if stream not in _YAML:
            _YAML[stream] = yaml.load(stream, Loader=loader)  # noqa: S506 - a safe loader
        return copy.deepcopy(_YAML[stream])

    yaml.safe_load = cached
    try:
        yield
    finally:
        yaml.safe_load = orig


@functools.lru_cache(maxsize=16)
def _scenario(name: str) -> Any:
    from flightsw.scenario import load_scenario

    return load_scenario(name)


@functools.lru_cache(maxsize=16)
def _bank_limit_rad(mission: str) -> float:
    from flightsw.guidance import load_mission

    return float(load_mission(mission).limits.max_bank_rad)


@functools.lru_cache(maxsize=4)
def _airframe(name: str) -> Any:
    from src_common.config import load_airframe

    return load_airframe(name)


def fly_arguments(params: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """``(scenario, keyword arguments of fly())`` for a run's parameters."""
    from sim.perturb import ModelFactors

    scn = _scenario(params.get("scenario", DEFAULT_SCENARIO))
    arch = params.get("arch", "lq-alloc")
    changes: dict[str, Any] = {}
    if "weights" in params:
        changes["weights"] = {**scn.weights, arch: params["weights"]}
    wind = np.array(scn.wind_ned, dtype=float)
    if "wind.speed_mps" in params:
        frm = params["wind.from_deg"] * DEG
        wind[0] = -params["wind.speed_mps"] * math.cos(frm)
        wind[1] = -params["wind.speed_mps"] * math.sin(frm)
    for i, c in enumerate(("north", "east", "down")):
        if f"wind.{c}_mps" in params:
            wind[i] = params[f"wind.{c}_mps"]
    if not np.array_equal(wind, scn.wind_ned):
        changes["wind_ned"] = wind
    if changes:
        scn = dataclasses.replace(scn, **changes)
    factors = {k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("factors.")}
    noise = {k.split(".", 2)[2]: v for k, v in params.items() if k.startswith("nav.noise.")}
    noise = {k: v for k, v in noise.items() if v > 0}
    tau = {k.split(".", 2)[2]: v for k, v in params.items() if k.startswith("nav.noise_tau_s.")}
    tau = {k: v for k, v in tau.items() if v > 0 and k in noise}
    surface = params.get("stuck.surface", "none")
    kw: dict[str, Any] = {
        "arch": arch,
        "actuators": params.get("actuators", "realistic"),
        "turbulence": params.get("turbulence.level", "none"),
        "seed": int(params["turbulence.seed"]),
        "duration_s": params.get("duration_s"),
        "turbulence_start": params.get("turbulence.start"),
        "turbulence_scale": float(params.get("turbulence.scale", 1.0)),
        "stuck": None if surface == "none" else (surface, params.get("stuck.at_s")),
        "factors": ModelFactors.from_mapping(factors, "campaign factors") if factors else None,
        "nav_noise": noise or None,
        "nav_noise_tau_s": tau or None,
        "nav_delay_s": float(params.get("nav.delay_s", 0.0)),
        "nav_seed": int(params["nav.seed"]),
        "record": True,
    }
    return scn, kw


def run_metrics(res: dict, scn: Any) -> dict[str, Any]:
    """The flat metrics of a flight (:data:`flightsw.campaign.spec.METRICS`)."""
    from flightsw.launch import clean_json
    from flightsw.scenario import leg_metrics

    m = res["metrics"]
    out: dict[str, Any] = {k: m[k] for k in _SCALARS if k in m}
    log = res["log"]
    if log is not None and len(log["t"]):
        lm = leg_metrics(_airframe(scn.airframe), log, 0.0, math.inf, scn.dt)
        out["max_bank_error_deg"] = lm["max_bank_error_deg"]
        bank = lm["max_bank_error_deg"] * DEG
        out["lost_control"] = bool(not math.isfinite(bank) or bank > _bank_limit_rad(
            scn.mission))
    else:
        out["max_bank_error_deg"] = None
        out["lost_control"] = True
    st = m.get("stuck")
    if st is not None:
        out["stuck_detected"] = st["detected"]
        out["stuck_detection_delay_s"] = st["detection_delay_s"]
        out["stuck_leg_completed"] = st["leg_completed"]
    return clean_json(out)[0]


def fly_run(campaign: Any, index: int) -> dict[str, Any]:
    """Fly run ``index`` of ``campaign``; returns its record.

    The record: ``index``, ``params`` (every draw), ``metrics``, ``passed``,
    ``failures`` (the criteria it broke, one line each), ``error`` (a run that
    could not be flown: its exception in one line; such a run fails),
    ``wall_s`` (wall seconds of the flight) and ``host`` (``name:pid``).
    """
    from flightsw.scenario import fly

    params = sample(campaign, index)
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {}
    error = None
    try:
        with yaml_cache():
            scn, kw = fly_arguments(params)
            res = fly(scn, **kw)
            metrics = run_metrics(res, scn)
    except Exception as exc:  # noqa: BLE001 - a run that cannot fly is a failed run, said
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
    failures = [f for f in (c.failure(metrics) for c in campaign.criteria) if f]
    if error:
        failures.insert(0, f"error: {error}")
    return {"index": int(index), "params": params, "metrics": metrics,
            "passed": not failures, "failures": failures, "error": error,
            "wall_s": round(time.perf_counter() - t0, 4),
            "host": f"{socket.gethostname()}:{os.getpid()}"}
