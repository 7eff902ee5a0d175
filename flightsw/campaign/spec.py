"""The campaign file: what is flown, what is dispersed and how, and what passes.

A campaign file (``config/campaigns/NAME.yaml``)::

    kind: campaign
    name: smoke
    description: ...
    seed: 1                    # the campaign seed: every run's draws follow from it
    runs: 24
    parameters:                # target: a fixed value, or {dist: ..., ...}
      scenario: hold
      duration_s: 5.0
      factors.cm_alpha: {dist: uniform, low: 0.8, high: 1.2}
      turbulence.level: moderate
    criteria:                  # metric: {max: x} | {min: x} | {equals: v}
      departed: {equals: false}
      max_alt_error_m: {max: 5.0}
    report: {worst: 5, rank_by: max_alt_error_m, group_by: [arch]}

Every error is a :class:`~src_common.config.ConfigError` naming the file and
the key. The targets a parameter may set are :data:`TARGETS` (plus one
``factors.NAME`` per :class:`sim.perturb.ModelFactors` field and one
``nav.noise.CHANNEL`` per :data:`flightsw.hal.inproc.NAV_NOISE_CHANNELS`); the
distributions are in :mod:`flightsw.campaign.sampling`.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from src_common.config import ConfigError, Section, config_dir, load_yaml, resolve_config

SURFACES = ("none", "rudder", "elevon_left", "elevon_right", "flap")
SEED_MAX = 0xFFFFFFFF


@dataclass(frozen=True)
class Target:
    """What a parameter sets, and the values it takes.

    ``kind`` is ``"float"``, ``"int"`` or ``"str"``; ``lo``/``hi`` bound a
    number (``lo_open``: strictly above ``lo``); ``choices`` lists a string's
    values (None: any, checked by ``check``, e.g. a scenario that loads).
    """

    kind: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] | None = None

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is not a value of this target, or None."""
        if self.kind == "str":
            if not isinstance(v, str):
                return f"expected a string, got {v!r}"
            if self.choices is not None and v not in self.choices:
                return f"must be one of {self.choices}, got {v!r}"
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return f"expected a number, got {v!r}"
        if self.kind == "int" and not isinstance(v, int):
            return f"expected an integer, got {v!r}"
        if not math.isfinite(v):
            return f"must be finite, got {v!r}"
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return f"must be {'>' if self.lo_open else '>='} {self.lo:g}, got {v!r}"
        if self.hi is not None and v > self.hi:
            return f"must be <= {self.hi:g}, got {v!r}"
        return None

    @property
    def bounded(self) -> bool:
        return self.lo is not None or self.hi is not None


def _targets() -> dict[str, Target]:
    from flightsw.control.schedule import ARCHS
    from flightsw.hal.inproc import NAV_NOISE_CHANNELS
    from flightsw.scenario import TURBULENCE
    from sim.model import TURBULENCE_STARTS
    from sim.perturb import OFFSET_FIELDS, ModelFactors

    t: dict[str, Target] = {
        "scenario": Target("str", "closed-loop scenario name or file (default: mission, the "
                                  "default mission in one flight)"),
        "arch": Target("str", "control architecture (default lq-alloc)", choices=ARCHS),
        "weights": Target("str", "LQ weight set of config/control/lq.yaml (default: the "
                                 "scenario's for the architecture)"),
        "actuators": Target("str", "actuator model of the design and the simulator "
                                   "(default realistic)", choices=("instant", "realistic")),
        "duration_s": Target("float", "simulated seconds (default: the scenario's)", lo=0.0,
                             lo_open=True),
        "turbulence.level": Target("str", "Dryden level (default none)", choices=TURBULENCE),
        "turbulence.scale": Target("float", "the level's gust times this (sigmas scaled; "
                                            "default 1)", lo=0.0, lo_open=True),
        "turbulence.seed": Target("int", "Dryden seed (default: drawn per run)", lo=0,
                                  hi=SEED_MAX),
        "turbulence.start": Target("str", "Dryden filters at rest or stationary at t = 0 "
                                          "(default: the scenario's)",
                                   choices=TURBULENCE_STARTS),
        "wind.north_mps": Target("float", "steady wind, north component (the air's "
                                          "velocity; default: the scenario's)"),
        "wind.east_mps": Target("float", "steady wind, east component"),
        "wind.down_mps": Target("float", "steady wind, down component"),
        "wind.speed_mps": Target("float", "steady horizontal wind speed (with wind.from_deg; "
                                          "not with wind.north_mps / wind.east_mps)", lo=0.0),
        "wind.from_deg": Target("float", "direction the horizontal wind blows from, deg "
                                         "true"),
        "stuck.surface": Target("str", "surface stuck in flight (default none)",
                                choices=SURFACES),
        "stuck.at_s": Target("float", "when it sticks, s (default: the start of the "
                                      "mission's first turn or descent leg)", lo=0.0),
        "nav.delay_s": Target("float", "delay of the nav input, s (whole steps; default 0)",
                              lo=0.0),
        "nav.seed": Target("int", "seed of the nav noise (default: drawn per run)", lo=0,
                           hi=SEED_MAX),
    }
    for ch in NAV_NOISE_CHANNELS:
        t[f"nav.noise.{ch}"] = Target("float", f"noise sigma on the nav input's "
                                               f"{ch.rsplit('_', 1)[0]} (default 0)", lo=0.0)
        t[f"nav.noise_tau_s.{ch}"] = Target(
            "float", f"correlation time of the {ch.rsplit('_', 1)[0]} noise, s (first-order "
                     "Gauss-Markov; default 0: white)", lo=0.0)
    for f in ModelFactors.field_names():
        if f in OFFSET_FIELDS:
            t[f"factors.{f}"] = Target("float", f"model offset {f} (default 0)")
        else:
            t[f"factors.{f}"] = Target("float", f"model scale factor {f} (default 1)", lo=0.0,
                                       lo_open=True)
    return t


_TARGETS: dict[str, Target] | None = None


def targets() -> dict[str, Target]:
    """Every parameter a campaign may set: name -> :class:`Target`."""
    global _TARGETS
    if _TARGETS is None:
        _TARGETS = _targets()
    return _TARGETS


#: the run's metrics (:func:`flightsw.campaign.run.run_metrics`) a criterion or a
#: report may name, and what each is
METRICS: dict[str, str] = {
    "departed": "the state diverged, the altitude went below 0, or the HAL latched failsafe",
    "lost_control": "the bank left its reference by more than the mission's bank limit",
    "duration_s": "simulated seconds flown",
    "max_alt_error_m": "largest altitude error",
    "mean_abs_alt_error_m": "mean absolute altitude error",
    "rms_alt_error_m": "RMS altitude error",
    "steady_alt_error_m": "mean altitude error over the scenario's last steady window",
    "max_path_error_m": "largest horizontal distance to the reference",
    "max_cross_track_m": "largest cross-track error",
    "max_bank_error_deg": "largest bank error",
    "max_attitude_error_deg": "largest attitude error after settle_from_s",
    "settling_time_s": "time until the attitude stays within the settle band",
    "limit_violations": "ticks with a surface beyond its travel or rate limit",
    "time_at_limit_s": "time with a surface at its stop or its rate limit",
    "saturated_fraction": "fraction of ticks the allocator left demand unmet",
    "max_surface_deg": "largest rudder or elevon deflection",
    "max_surface_rate_deg_s": "largest rudder or elevon rate",
    "max_flap_from_trim_deg": "largest flap excursion from its scheduled trim",
    "max_thrust_N": "largest thrust",
    "final_alt_m": "altitude at the end",
    "start_trim_ok": "the dispersed model trimmed at the start",
    "stuck_detected": "the flight software detected the stuck surface",
    "stuck_detection_delay_s": "from the stick to its detection",
    "stuck_leg_completed": "the stuck leg flown to its end under control",
}

CRITERION_OPS = ("max", "min", "equals")
REPORT_KEYS = ("worst", "rank_by", "group_by", "metrics", "histograms")
TOP_KEYS = ("kind", "name", "description", "seed", "runs", "parameters", "criteria", "report",
            "notes", "extends")
#: error metrics of the report's sensitivity table and histograms, by default
DEFAULT_REPORT_METRICS = ("max_alt_error_m", "rms_alt_error_m", "max_path_error_m",
                          "max_bank_error_deg", "max_attitude_error_deg", "time_at_limit_s")


@dataclass(frozen=True)
class Criterion:
    """``metric`` must be ``<= max``, ``>= min`` or ``== equals`` for a run to pass."""

    metric: str
    op: str
    value: Any

    def failure(self, metrics: dict[str, Any]) -> str | None:
        """Why the run fails this criterion, or None when it passes."""
        v = metrics.get(self.metric)
        if self.op == "equals":
            return None if v == self.value else f"{self.metric} = {v!r}, expected {self.value!r}"
        if v is None or isinstance(v, bool) or not math.isfinite(float(v)):
            return f"{self.metric} = {v!r}, not a finite number"
        if self.op == "max" and v > self.value:
            return f"{self.metric} = {v:.6g} > {self.value:g}"
        if self.op == "min" and v < self.value:
            return f"{self.metric} = {v:.6g} < {self.value:g}"
        return None

    def describe(self) -> str:
        sym = {"max": "<=", "min": ">=", "equals": "=="}[self.op]
        return f"{self.metric} {sym} {self.value}"


@dataclass(frozen=True)
class ReportSpec:
    worst: int = 5
    rank_by: str | None = None
    group_by: tuple[str, ...] = ()
    metrics: tuple[str, ...] = DEFAULT_REPORT_METRICS
    histograms: tuple[str, ...] = DEFAULT_REPORT_METRICS


@dataclass(frozen=True)
class Campaign:
    """A loaded, checked campaign (:func:`load_campaign`).

    ``parameters`` maps a target name to its distribution
    (:class:`flightsw.campaign.sampling.Distribution`), in the file's order.
    ``digest`` is a hash of the file's content as loaded: a resumed campaign
    must have the same.
    """

    name: str
    source: str
    description: str
    seed: int
    runs: int
    parameters: dict[str, Any]
    criteria: tuple[Criterion, ...]
    report: ReportSpec
    digest: str
    grid_size: int = 1
    raw: dict[str, Any] = field(default_factory=dict)

    def dispersed(self) -> list[str]:
        """The parameters that vary from run to run (not ``fixed``), in the file's order."""
        return [k for k, d in self.parameters.items() if d.kind != "fixed"]


def campaign_names() -> list[str]:
    """The campaigns in ``config/campaigns/``."""
    return sorted(p.stem for p in (config_dir() / "campaigns").glob("*.yaml"))


def _lq_sets() -> tuple[str, ...]:
    data = load_yaml(config_dir() / "control" / "lq.yaml")
    return tuple((data.get("sets") or {}).keys())


def _check_value(path: Path, key: str, target: str, tgt: Target, v: Any) -> None:
    problem = tgt.problem(v)
    if problem:
        raise ConfigError(path, key, problem)
    if target == "scenario":
        from flightsw.scenario import load_scenario

        try:
            load_scenario(v)
        except ConfigError as exc:
            raise ConfigError(path, key, f"scenario {v!r}: {exc}") from None
    elif target == "weights":
        sets = _lq_sets()
        if v not in sets:
            raise ConfigError(path, key, f"no LQ weight set {v!r} in config/control/lq.yaml; "
                              f"expected one of {sets}")


def _with_base(path: Path, data: dict[str, Any], seen: tuple[str, ...]) -> dict[str, Any]:
    """``data`` over the campaign it ``extends`` (checked on its own first).

    The child's ``parameters`` are merged over the base's, name by name (a
    parameter set to ``null`` is dropped); ``criteria`` and ``report`` likewise
    key by key; every other key replaces the base's. The same seed and the
    same parameter names give run ``i`` the base's run ``i``'s draws (the
    draws are per run and per name), so a child that changes only the
    architecture flies the base's runs paired, index for index.
    """
    base_name = data.get("extends")
    if base_name is None:
        return data
    if not isinstance(base_name, str) or not base_name:
        raise ConfigError(path, "extends", f"expected a campaign name or file, got {base_name!r}")
    try:
        base_path = resolve_config(base_name, "campaigns")
    except ConfigError as exc:
        raise ConfigError(path, "extends", str(exc)) from None
    if str(base_path) in seen + (str(path),):
        raise ConfigError(path, "extends", f"{base_name!r} extends this file again (a cycle)")
    base = _with_base(base_path, load_yaml(base_path), seen + (str(path),))
    load_campaign(base_path)  # the base's own errors name the base file
    out = {k: v for k, v in base.items() if k not in ("extends", "notes")}
    for key, val in data.items():
        if key in ("parameters", "criteria", "report") and isinstance(val, dict) and (
                isinstance(out.get(key), dict)):
            merged = dict(out[key])
            for k, v in val.items():
                if v is None:
                    merged.pop(k, None)
                else:
                    merged[k] = v
            out[key] = merged
        elif key != "extends":
            out[key] = val
    out["extends"] = base_name
    return out


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Read and check a campaign file (``config/campaigns/NAME.yaml`` or a path).

    Raises
    ------
    ConfigError
        Naming the file and the key: an unknown key, target or distribution,
        a value outside its target's range, a criterion on an unknown metric.
    """
    from flightsw.campaign.sampling import parse_distribution

    path = resolve_config(name_or_path, "campaigns")
    data = _with_base(path, load_yaml(path), ())
    root = Section(data, path)
    root.only(TOP_KEYS)
    if root.str("kind", "") != "campaign":
        raise ConfigError(path, "kind", "not a campaign file ('kind: campaign')")
    seed = root.int("seed", min=0)
    if seed > SEED_MAX:
        raise ConfigError(path, "seed", f"must be <= {SEED_MAX}, got {seed}")
    runs = root.int("runs", min=1)
    params = root.section("parameters", required=False)
    tg = targets()
    dists: dict[str, Any] = {}
    for name, spec in params.data.items():
        key = params._key(str(name))
        if name not in tg:
            raise ConfigError(path, key, _unknown_target(str(name), tg))
        dist = parse_distribution(spec, tg[name], path, key)
        for v in dist.values():
            _check_value(path, key, name, tg[name], v)
        dists[name] = dist
    if ("wind.speed_mps" in dists or "wind.from_deg" in dists) and (
            "wind.north_mps" in dists or "wind.east_mps" in dists):
        raise ConfigError(path, params._key("wind.speed_mps"), "give the horizontal wind as "
                          "wind.speed_mps / wind.from_deg or as wind.north_mps / "
                          "wind.east_mps, not both")
    if ("wind.speed_mps" in dists) != ("wind.from_deg" in dists):
        missing = "wind.from_deg" if "wind.speed_mps" in dists else "wind.speed_mps"
        raise ConfigError(path, params._key(missing), "missing (wind.speed_mps and "
                          "wind.from_deg go together)")
    stuck_vals = [v for v in dists["stuck.surface"].values() if v != "none"] if (
        "stuck.surface" in dists) else []
    arch_vals = dists["arch"].values() if "arch" in dists else ["lq-alloc"]
    if stuck_vals and any(a != "lq-alloc" for a in arch_vals):
        raise ConfigError(path, params._key("stuck.surface"), "only lq-alloc re-allocates "
                          "around a stuck surface; this campaign also flies "
                          f"{sorted(set(arch_vals) - {'lq-alloc'})}")
    if "stuck.at_s" in dists and "stuck.surface" not in dists:
        raise ConfigError(path, params._key("stuck.at_s"), "needs stuck.surface")
    grid = 1
    for d in dists.values():
        if d.kind == "grid":
            grid *= len(d.values())
    if runs % grid:
        raise ConfigError(path, "runs", f"must be a multiple of {grid} (the grid parameters' "
                          f"combinations), got {runs}")
    crit = root.section("criteria", required=False)
    criteria = []
    for metric, spec in crit.data.items():
        key = crit._key(str(metric))
        if metric not in METRICS:
            raise ConfigError(path, key, f"unknown metric; expected one of "
                              f"{', '.join(METRICS)}")
        if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in CRITERION_OPS:
            raise ConfigError(path, key, f"expected {{op: value}} with op one of "
                              f"{CRITERION_OPS}, got {spec!r}")
        op, value = next(iter(spec.items()))
        sec = Section(spec, path, key)
        if op == "equals":
            if not isinstance(value, (bool, int, float)) or (
                    isinstance(value, float) and not math.isfinite(value)):
                raise ConfigError(path, f"{key}.{op}", f"expected true/false or a number, "
                                  f"got {value!r}")
        else:
            value = sec.float(op)
        criteria.append(Criterion(str(metric), op, value))
    report = _report_spec(root.section("report", required=False), dists, criteria)
    digest = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()
    return Campaign(name=root.str("name"), source=str(path),
                    description=root.str("description", ""), seed=seed, runs=runs,
                    parameters=dists, criteria=tuple(criteria), report=report,
                    digest=digest[:16], grid_size=grid, raw=data)


def _unknown_target(name: str, tg: dict[str, Target]) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(tg), n=3)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    groups = sorted({k.split(".")[0] + (".*" if "." in k else "") for k in tg})
    return f"unknown parameter{hint}; expected one of {', '.join(groups)} (docs/campaign.md)"


def _metric_list(sec: Section, key: str, default: tuple[str, ...]) -> tuple[str, ...]:
    val = sec.data.get(key, list(default))
    if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
        raise ConfigError(sec.path, sec._key(key), f"expected a list of metric names, "
                          f"got {val!r}")
    for v in val:
        if v not in METRICS:
            raise ConfigError(sec.path, sec._key(key), f"unknown metric {v!r}; expected one "
                              f"of {', '.join(METRICS)}")
    return tuple(val)


def _report_spec(sec: Section, dists: dict[str, Any], criteria: list[Criterion]) -> ReportSpec:
    sec.only(REPORT_KEYS)
    worst = sec.int("worst", 5, min=0)
    default_rank = next((c.metric for c in criteria if c.op == "max"), "max_alt_error_m")
    rank_by = sec.str("rank_by", default_rank)
    if rank_by not in METRICS:
        raise ConfigError(sec.path, sec._key("rank_by"), f"unknown metric {rank_by!r}; "
                          f"expected one of {', '.join(METRICS)}")
    group_by = sec.data.get("group_by", [])
    if not isinstance(group_by, list) or not all(isinstance(g, str) for g in group_by):
        raise ConfigError(sec.path, sec._key("group_by"), f"expected a list of parameter "
                          f"names, got {group_by!r}")
    for g in group_by:
        if g not in dists:
            raise ConfigError(sec.path, sec._key("group_by"), f"{g!r} is not a parameter of "
                              f"this campaign")
    return ReportSpec(worst=worst, rank_by=rank_by, group_by=tuple(group_by),
                      metrics=_metric_list(sec, "metrics", DEFAULT_REPORT_METRICS),
                      histograms=_metric_list(sec, "histograms", DEFAULT_REPORT_METRICS))
