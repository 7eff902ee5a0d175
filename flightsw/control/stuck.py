"""Stuck control surfaces: detection from position feedback, and what the chain needs.

A surface is *stuck* when it stays at one position whatever it is commanded (a
jammed linkage, a servo that stopped). The flight software learns it in two
ways (issue 11):

- **declared**: by a ground command or the vehicle config, through
  :meth:`flightsw.control.chain.ControlChain.declare_stuck` (with the position,
  or at the measured one);
- **detected** from the measured surface positions of the nav vector
  (``src_common.state.NAV_ACT``, where the HAL has them) by
  :class:`StuckDetector`.

The detector runs the servo model the airframe config gives (second order,
natural frequency and damping, rate limit and hard stops, the simulator's
form, ``sim/actuators.py``) on the commands the chain actually sent, and
compares its expected position with the measured one. Per surface, with the
thresholds of the ``stuck:`` section of ``config/control/allocation.yaml``:

    residual  = |measured - expected| > residual_deg          (it is not where it should be)
    still     = the measured position has stayed within still_deg of one value
    stuck     when both have held for persist_s without a break

A healthy surface that is still is where the model puts it (residual near
zero), and a surface that lags or is slow still moves (not still), so neither
condition alone is enough and both together are the signature. A surface
stuck where it is commanded to stay is not detected, and needs not be: it
does what it is told. A measurement whose time has not advanced (a stale or
frozen nav) is not compared; after a gap of more than one and a half ticks
(a nav dropout, a slip) the model restarts from the measured positions.

The feedback must be the surfaces' measured positions: a HAL that reports
its own commands there (the hardware binding's echo) would look like an
instant actuator against the servo model; turn detection off for it
(``stuck.detect: false``, or ``ControlChain(..., detect_stuck=False)``).
The detection is latched; :meth:`StuckDetector.clear` re-arms a surface (the
chain's ``clear_stuck``).

The detector is pure in time: the time is an argument; per tick it does two
compiled loops over four surfaces in preallocated arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from src_common.config import ConfigError, Section, load_yaml, resolve_config
from src_common.jit import njit

# the surfaces, their indices and the --stuck argument: one definition for the
# simulator and the flight software (re-exported here)
from src_common.surfaces import (  # noqa: F401
    N_SURF,
    SURFACES,
    parse_stuck_arg,
    surface_index,
    surface_limits,
)

DEG = math.pi / 180.0


#: reasons of a stuck event (:attr:`ControlChain.stuck_reason`), preformatted
REASON_DECLARED = "declared stuck"
REASON_DETECTED = "detected stuck: still, away from the servo model"
REASON_CLEARED = "cleared"


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class StuckConfig:
    """Thresholds of the detector (``stuck:`` in ``config/control/allocation.yaml``).

    Attributes
    ----------
    detect : bool
        Run the detector (the feedback must be real surface positions).
    residual_rad, still_rad : float
        A surface is away from the model beyond ``residual_rad`` and has
        moved less than ``still_rad``...
    persist_s : float
        ...for this long: stuck.
    substep_wn_h : float
        The servo model's sub-step: ``wn h`` at most this (as the simulator).
    allocation_variant : str
        The allocation flown while a surface is stuck when the configured one
        has no flap (a variant of ``allocation.yaml`` with the flap; "" for none).
    release_flap_rad : float
        When the last stuck surface is freed, that allocation is flown on until
        its flap command is back within this of its trim, so the hand-back to
        the configured allocation (flap at trim) is no step.
    source : str
        The file.
    """

    detect: bool
    residual_rad: float
    still_rad: float
    persist_s: float
    substep_wn_h: float
    release_flap_rad: float
    allocation_variant: str = ""
    source: str = "<memory>"


def load_stuck_config(name_or_path: str | Path = "allocation") -> StuckConfig:
    """The ``stuck:`` section of ``config/control/<name>.yaml``, validated.

    Raises
    ------
    ConfigError
        Naming the file and the dotted key (``stuck.residual_deg`` ...).
    """
    path = resolve_config(name_or_path, "control")
    sec = Section(load_yaml(path), path).section("stuck")
    allowed = {"detect", "residual_deg", "still_deg", "persist_s", "model_substep_wn_h",
               "allocation_variant", "release_flap_deg"}
    for k in sec.data:
        if k not in allowed:
            raise ConfigError(path, f"stuck.{k}", f"unknown key; expected {sorted(allowed)}")
    residual = sec.float("residual_deg", positive=True) * DEG
    still = sec.float("still_deg", positive=True) * DEG
    if still >= residual:
        raise ConfigError(path, "stuck.still_deg", "must be below stuck.residual_deg (a "
                          "surface still within the residual would never be told apart)")
    return StuckConfig(detect=sec.bool("detect", True), residual_rad=residual, still_rad=still,
                       persist_s=sec.float("persist_s", positive=True),
                       substep_wn_h=sec.float("model_substep_wn_h", positive=True),
                       allocation_variant=sec.str("allocation_variant", ""),
                       release_flap_rad=sec.float("release_flap_deg", positive=True) * DEG,
                       source=str(path))


# --------------------------------------------------------------------------- kernels


@njit
def servo_predict(pos, rate, cmd, lo, hi, rate_limit, zoh, nsub, h):
    """Advance the expected positions one tick with the commands sent (in place).

    The simulator's servo form: exact second-order sub-steps, the increment
    and the rate clipped to the rate limit, hard stops. ``cmd`` may be longer
    than ``pos`` (the 5-vector with the throttle).
    """
    p00, p01, p10, p11, g0, g1 = zoh[0], zoh[1], zoh[2], zoh[3], zoh[4], zoh[5]
    dmax = rate_limit * h
    for i in range(pos.shape[0]):
        c = min(max(cmd[i], lo[i]), hi[i])
        x = pos[i]
        v = rate[i]
        for _ in range(nsub):
            xn = p00 * x + p01 * v + g0 * c
            vn = p10 * x + p11 * v + g1 * c
            dx = min(max(xn - x, -dmax), dmax)
            vn = min(max(vn, -rate_limit), rate_limit)
            x += dx
            if x >= hi[i]:
                x = hi[i]
                vn = min(vn, 0.0)
            elif x <= lo[i]:
                x = lo[i]
                vn = max(vn, 0.0)
            v = vn
        pos[i] = x
        rate[i] = v


@njit
def detect_step(t, meas, expected, anchor, t_anchor, t_away, stuck, residual, still,
                persist):
    """One detector update at time ``t``; returns the bit mask of surfaces found stuck now.

    ``anchor``/``t_anchor``: the value the measurement has stayed within
    ``still`` of, since when; ``t_away``: since when the residual has been
    above ``residual`` (``inf`` while it is not). ``stuck`` (latched) is set
    for the surfaces found.
    """
    found = 0
    for i in range(expected.shape[0]):
        m = meas[i]
        if abs(m - anchor[i]) > still:
            anchor[i] = m
            t_anchor[i] = t
        if abs(m - expected[i]) > residual:
            if t_away[i] == math.inf:
                t_away[i] = t
        else:
            t_away[i] = math.inf
        if stuck[i]:
            continue
        if t - t_away[i] >= persist and t - t_anchor[i] >= persist:
            stuck[i] = True
            found |= 1 << i
    return found


# --------------------------------------------------------------------------- detector


class StuckDetector:
    """Stuck surfaces from measured positions against the servo model of the commands.

    Parameters
    ----------
    cfg
        Thresholds (:func:`load_stuck_config`).
    actuators
        The airframe's ``ActuatorConfig`` (servo model, rate limit, stops).
    dt
        The tick, s (the model's step).
    instant
        Instant actuators (the expected position is the clipped command).

    Attributes
    ----------
    stuck : ndarray of bool, shape (4,)
        Latched detections (actuator order).
    position : ndarray, shape (4,)
        The measured position of each surface when it was found stuck, rad.
    expected : ndarray, shape (4,)
        The model's position for the next measurement.
    """

    def __init__(self, cfg: StuckConfig, actuators, dt: float, instant: bool = False):
        self.cfg = cfg
        self.instant = bool(instant)
        a = actuators
        self.lo, self.hi = surface_limits(a)
        self.rate_limit = float(a.rate_limit_rad_s)
        self._servo = (a.natural_frequency_rad_s, a.damping)
        self._zoh = np.zeros(6)
        self._set_dt(dt)
        self.expected = np.zeros(N_SURF)
        self.rate = np.zeros(N_SURF)
        self.stuck = np.zeros(N_SURF, dtype=np.bool_)
        self.position = np.zeros(N_SURF)
        self._anchor = np.zeros(N_SURF)
        self._t_anchor = np.zeros(N_SURF)
        self._t_away = np.full(N_SURF, math.inf)
        self._meas = np.zeros(N_SURF)
        self._t_last = -math.inf

    def _set_dt(self, dt: float) -> None:
        from flightsw.control.lq import zoh

        wn, z = self._servo
        self.dt = float(dt)
        self.nsub = max(1, math.ceil(wn * self.dt / self.cfg.substep_wn_h - 1e-9))
        self.h = self.dt / self.nsub
        A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * z * wn]])
        phi, g = zoh(A, np.array([[0.0], [wn * wn]]), self.h)
        self._zoh[:] = (phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1], g[0, 0], g[1, 0])

    def reset(self, pos: np.ndarray, t: float) -> None:
        """The surfaces are at ``pos`` (>= 4 values, actuator order) at rest at time ``t``.

        Latched detections stay (a stuck surface stays stuck across an engagement).
        """
        for i in range(N_SURF):
            self.expected[i] = pos[i]
            self._anchor[i] = pos[i]
        self.rate[:] = 0.0
        self._t_anchor[:] = t
        self._t_away[:] = math.inf
        self._t_last = -math.inf

    def predict(self, cmd: np.ndarray, dt: float) -> None:
        """The commands ``cmd`` (>= 4, actuator order) were sent for ``dt``: advance the model."""
        if self.instant:
            for i in range(N_SURF):
                self.expected[i] = min(max(cmd[i], self.lo[i]), self.hi[i])
            return
        if dt != self.dt and dt > 0.0:
            self._set_dt(dt)  # another tick length: re-discretise (not on the regular path)
        servo_predict(self.expected, self.rate, cmd, self.lo, self.hi, self.rate_limit,
                      self._zoh, self.nsub, self.h)

    def update(self, t: float, meas: np.ndarray) -> int:
        """Compare the measured positions (>= 4, actuator order) at time ``t``.

        Returns the bit mask (bit i: surface i) of surfaces found stuck at this
        update; their :attr:`position` is the measured one.
        """
        for i in range(N_SURF):
            self._meas[i] = meas[i]
        if not t > self._t_last:
            return 0  # the same (or an older) measurement: a stale nav says nothing new
        if t - self._t_last > 1.5 * self.dt:
            # ticks without a measurement (a nav dropout, a slip, the first one):
            # the model did not see what the surfaces did meanwhile; start again
            # from where they are
            self.reset(self._meas, t)
        self._t_last = t
        found = detect_step(t, self._meas, self.expected, self._anchor, self._t_anchor,
                            self._t_away, self.stuck, self.cfg.residual_rad,
                            self.cfg.still_rad, self.cfg.persist_s)
        if found:
            for i in range(N_SURF):
                if found & (1 << i):
                    self.position[i] = self._meas[i]
        return found

    def residual(self, i: int) -> float:
        """Measured minus expected position of surface ``i`` at the last update, rad."""
        return float(self._meas[i] - self.expected[i])

    def clear(self, i: int) -> None:
        """Re-arm surface ``i`` (its detection is dropped; timers restart)."""
        self.stuck[i] = False
        self._t_away[i] = math.inf
