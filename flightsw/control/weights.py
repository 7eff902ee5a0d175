"""LQ weight sets from ``config/control/lq.yaml`` (Bryson maxima, thesis 5.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flightsw.control.compensator import CompensatorSpec
from src_common.config import ConfigError, Section, load_yaml, resolve_config

DEG = np.pi / 180.0
DISTURBANCES = ("none", "dryden")
#: where the ``lq-alloc`` controller takes its servo and engine states from: its
#: internal models driven by its own commands, or the measured surface positions
#: (nav ``NAV_ACT``; rates by their backward difference over the tick) and thrust
ACTUATOR_FEEDBACK = ("model", "measured")


@dataclass(frozen=True)
class DesignWeights:
    """Bryson maxima of one weight set, in SI units, in design-state order."""

    name: str
    model: str  # "force" (thesis, six body forces/moments) or "actuator" (ours)
    state_max: np.ndarray
    input_max: np.ndarray
    integrators: tuple[str, ...]
    actuator_max: np.ndarray  # (position rad, rate rad/s) for actuator states, if designed
    # "none", or "dryden": the turbulence as a disturbance model (gust states
    # with the MIL-F-8785C scale lengths; their gains feed the measured gust forward)
    disturbance: str = "none"
    # Bryson maxima of the command rate (rudder, eL, eR rad/s, throttle /s):
    # a command-rate (frequency-shaped) design; None: the plain design
    command_rate_max: np.ndarray | None = None
    # the split flap as a scheduled pitch trim: at each design point the flap
    # (within its limits) that trims the symmetric elevon to this angle (rad);
    # None: flap at zero (the thesis, 5.2)
    flap_trim_elevon: float | None = None
    # a variant of config/control/allocation.yaml (``variants``) the controller
    # allocates with, e.g. "flap-secondary"; None: the plain allocation
    allocation_variant: str | None = None
    # the controller's servo and engine states (:data:`ACTUATOR_FEEDBACK`); the
    # design (K) is the same either way
    actuator_feedback: str = "model"
    # time constant (s) of a first-order low-pass on the measured gust before its
    # feed-forward (outside the stabilising loop); 0: unfiltered
    gust_filter_s: float = 0.0
    # a series lead-lag on the symmetric elevon command (flightsw.control.compensator,
    # outside the LQ design: K is the same with or without it); None: none
    pitch_compensator: CompensatorSpec | None = None

    def _slot(self, key: str) -> tuple[str, tuple[int, ...]]:
        """Where a named Bryson maximum lives: (array, indices); ValueError if nowhere.

        Keys: ``alt_m`` and ``xtrack_m`` (position maxima), ``alt_integral`` (the
        altitude integrator's, m s), ``elevon_rad`` (both elevons' input maximum).
        """
        if key == "alt_m":
            return "state_max", (2,)
        if key == "xtrack_m":
            return "state_max", (1,)
        if key == "alt_integral" and "alt" in self.integrators:
            return "state_max", (self.state_max.size - len(self.integrators)
                                 + self.integrators.index("alt"),)
        if key == "elevon_rad" and self.model == "actuator":
            return "input_max", (1, 2)
        raise ValueError(f"{key}: not a maximum of weight set {self.name!r}")

    def maximum(self, key: str) -> float:
        """The Bryson maximum called ``key`` (see :meth:`with_maxima`)."""
        arr, idx = self._slot(key)
        return float(getattr(self, arr)[idx[0]])

    def with_maxima(self, changes: dict[str, float]) -> DesignWeights:
        """A copy with some Bryson maxima changed (SI; the ground's LQ parameters).

        Keys: ``alt_m``, ``xtrack_m``, ``alt_integral``, ``elevon_rad``
        (:meth:`maximum`).
        """
        arrays = {"state_max": self.state_max.copy(), "input_max": self.input_max.copy()}
        for key, v in changes.items():
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{key}: a Bryson maximum must be finite and > 0, got {v}")
            arr, idx = self._slot(key)
            for i in idx:
                arrays[arr][i] = v
        return replace(self, **arrays)

    def state_max_for(self, with_actuators: bool) -> np.ndarray:
        """Bryson maxima in design-state order (12, [thr], [actuators], integrals, [gust]).

        Gust states are exogenous: unweighted (an infinite maximum).
        """
        k = len(self.integrators)
        cut = self.state_max.size - k
        base, ints = self.state_max[:cut], self.state_max[cut:]
        parts = [base]
        if with_actuators:
            parts.append(np.tile(self.actuator_max, 3))
        parts.append(ints)
        if self.disturbance != "none":
            parts.append(np.full(3, np.inf))
        return np.concatenate(parts)


def _actuator_option(sec: Section, model: str, key: str, what: str) -> bool:
    """Whether ``key`` is set; a ConfigError if it is, outside the actuator design model."""
    if not sec.has(key):
        return False
    if model != "actuator":
        raise ConfigError(sec.path, sec._key(key),
                          f"{what} needs the actuator design model")
    return True


def _actuator_maxima(sec: Section, surface: str, throttle: str) -> np.ndarray:
    """Bryson maxima of the four LQ inputs (rudder, eL, eR: one elevon key; throttle), SI."""
    el = sec.float(f"elevon{surface}", positive=True) * DEG
    return np.array([sec.float(f"rudder{surface}", positive=True) * DEG, el, el,
                     sec.float(f"throttle{throttle}", positive=True)])


def _set(sec: Section, name: str) -> DesignWeights:
    model = sec.str("model", choices=("force", "actuator"))
    pos = sec.vector("max_position_m", 3)
    vel = sec.vector("max_velocity_mps", 3)
    eul = sec.vector("max_euler_deg", 3) * DEG
    rates = sec.vector("max_rates_deg_s", 3) * DEG
    parts = [pos, vel, eul, rates]
    if model == "actuator":
        parts.append(np.array([sec.float("max_thrust_state", positive=True)]))
    ints = sec.section("integrators", required=False)
    names = []
    imax = []
    for key in ("alt", "xtrack"):
        if ints.has(key):
            names.append(key)
            imax.append(ints.float(key, positive=True))
    parts.append(np.array(imax))
    if model == "force":
        inp = sec.vector("max_inputs", 6)
    else:
        inp = _actuator_maxima(sec.section("max_inputs"), "_deg", "")
    state_max = np.concatenate(parts)
    if np.any(state_max <= 0):
        raise ConfigError(sec.path, sec.prefix, "every Bryson maximum must be positive")
    act_max = np.array([sec.float("max_actuator_deg", 20.0, positive=True) * DEG,
                        sec.float("max_actuator_rate_deg_s", 120.0, positive=True) * DEG])
    disturbance = sec.str("disturbance", "none", choices=DISTURBANCES)
    if disturbance != "none" and model != "actuator":
        raise ConfigError(sec.path, f"{sec.prefix}.disturbance",
                          "a disturbance model needs the actuator design model")
    rate_max = None
    if _actuator_option(sec, model, "max_command_rate", "a command-rate design"):
        rate_max = _actuator_maxima(sec.section("max_command_rate"), "_deg_s", "_per_s")
    flap_trim = None
    if _actuator_option(sec, model, "flap_trim_elevon_deg", "the flap trim"):
        flap_trim = sec.float("flap_trim_elevon_deg") * DEG
    variant = None
    if _actuator_option(sec, model, "allocation_variant", "an allocation variant"):
        variant = sec.str("allocation_variant")
        ap = resolve_config("allocation", "control")
        vs = load_yaml(ap).get("variants")
        if not isinstance(vs, dict) or not isinstance(vs.get(variant), dict):
            have = sorted(vs) if isinstance(vs, dict) else []
            raise ConfigError(sec.path, f"{sec.prefix}.allocation_variant",
                              f"no variant {variant!r} in {ap} (have {have})")
    feedback = "model"
    if _actuator_option(sec, model, "actuator_feedback", "actuator feedback"):
        feedback = sec.str("actuator_feedback", choices=ACTUATOR_FEEDBACK)
    gust_filter = 0.0
    if sec.has("gust_filter_s"):
        if disturbance == "none":
            raise ConfigError(sec.path, f"{sec.prefix}.gust_filter_s",
                              "a gust filter needs a disturbance model (disturbance: dryden)")
        gust_filter = sec.float("gust_filter_s")
        if not (math.isfinite(gust_filter) and gust_filter >= 0.0):
            raise ConfigError(sec.path, f"{sec.prefix}.gust_filter_s",
                              f"must be a finite time constant >= 0 s, got {gust_filter}")
    comp = None
    if _actuator_option(sec, model, "pitch_compensator", "a pitch compensator"):
        comp = _compensator(sec.section("pitch_compensator"))
    return DesignWeights(name, model, state_max, inp, tuple(names), act_max, disturbance,
                         rate_max, flap_trim, variant, feedback, gust_filter, comp)


def _compensator(sec: Section) -> CompensatorSpec:
    """``pitch_compensator: {gain, zeros_rad_s: [...], poles_rad_s: [...]}``."""
    sec.only(("gain", "zeros_rad_s", "poles_rad_s"))
    corners = {}
    for key in ("zeros_rad_s", "poles_rad_s"):
        v = sec.data.get(key)
        if not isinstance(v, list) or not v or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool)
                and math.isfinite(c) and c > 0 for c in v):
            raise ConfigError(sec.path, sec._key(key),
                              f"expected a list of corner frequencies, each finite and > 0 "
                              f"rad/s, got {v!r}")
        corners[key] = tuple(float(c) for c in v)
    if len(corners["zeros_rad_s"]) != len(corners["poles_rad_s"]):
        raise ConfigError(sec.path, sec._key("poles_rad_s"),
                          f"expected as many poles as zeros ({len(corners['zeros_rad_s'])}), "
                          f"got {len(corners['poles_rad_s'])}")
    return CompensatorSpec(sec.float("gain", positive=True), corners["zeros_rad_s"],
                           corners["poles_rad_s"])


def load_weights(name: str, path: str | Path = "lq") -> DesignWeights:
    """Load weight set ``name`` from ``config/control/lq.yaml`` (or a given file)."""
    p = resolve_config(path, "control")
    root = Section(load_yaml(p), p)
    sets = root.section("sets")
    if not sets.has(name):
        raise ConfigError(p, f"sets.{name}", f"no such weight set (have {sorted(sets.data)})")
    return _set(sets.section(name), name)
