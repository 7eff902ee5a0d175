"""Nav gate: every control tick, is the nav input fit to fly on?

:meth:`NavGate.check` classifies each sample (:class:`NavStatus`):

``OK``
    fresh, finite, valid, inside the envelope;
``NO_DATA``
    no sample ever received (the HAL's age is infinite) or no buffer;
``INVALID``
    the HAL says the sample is not valid (INS status bits, link state);
``NONFINITE``
    a field the chain uses (time, the 12-state, air data) or the clamp mask
    is NaN or infinite;
``STALE``
    the sample is older than ``stale_s`` (HAL age), or the nav's own time
    stamp ``nav[NAV_T]`` has not advanced for longer than ``stale_s``: a
    frozen INS that keeps sending the same frame;
``OUT_OF_ENVELOPE``
    Mach, altitude or alpha outside the aero tables, bank beyond its limit,
    or one of the configured clamp bits of ``nav[NAV_CLAMP]`` set (the
    model's tables clamped an input).

``OUT_OF_ENVELOPE`` is valid data: the aircraft *is* outside the envelope.
It is flagged (:attr:`NavGate.envelope_bits`, counters) and flown on. The
statuses ``NO_DATA`` .. ``STALE`` are dropouts.

Dropout behaviour (:class:`NavPhase`), designed for this pitch-unstable
airframe (open-loop pole about +16 rad/s: the pitch motion doubles every
45 ms; ``docs/navgate.md`` has the measurements behind the numbers):

``COAST``
    from the first rejected sample until ``timeout_s`` after the last good
    one. The chain holds its last good surface commands (:attr:`hold_outputs`:
    no controller update, integrators frozen) and :attr:`nav_for_control`
    is the last good sample propagated kinematically (:func:`propagate_nav`)
    so that guidance error and telemetry stay continuous. ``recover_samples``
    consecutive good samples end the dropout (:attr:`resumed` for one check)
    and the controller resumes on live data, bumplessly.
``TIMEOUT``
    ``timeout_s`` without good data: :attr:`action_due` is True for exactly
    one check, and the configured ``action`` (``terminate`` or
    ``hold_trim``) is the commander's to take. Outputs stay held until it
    does; good data still end the dropout as above (the commander decides
    what a recovery after a timeout means).

Before the first good sample the gate is in ``TIMEOUT`` without an action
(nothing was flying on it) and accepts the first good sample at once.

Per tick :meth:`NavGate.check` allocates nothing (tested with tracemalloc).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np

from src_common.config import ConfigError, Section, config_dir, load_yaml
from src_common.state import (
    N_NAV,
    NAV_ALPHA,
    NAV_ALT,
    NAV_CLAMP,
    NAV_MACH,
    NAV_QBAR,
    NAV_T,
    PHI,
    PSI,
    XN,
    ZE,
)

DEG = math.pi / 180.0

#: ``nav[NAV_CLAMP]`` bit names, bit k = 1 << k: the order of
#: ``sim.aero.buildup.CLAMP_NAMES`` (not imported: the onboard start runs
#: without the simulator; a test keeps the two equal)
CLAMP_BIT_NAMES = ("alpha", "altitude", "mach", "elevon_sym", "elevon_diff", "rudder", "flap",
                   "beta")

ACTIONS = ("terminate", "hold_trim")

# nav fields the chain reads and so must be finite: t, x(12), alpha, beta,
# airspeed, Mach, altitude, qbar. Thrust is not measured by an INS (NaN on the
# hardware binding); the actuator fields are the commanded outputs.
_N_FINITE = NAV_QBAR + 1
_I_PHI = NAV_T + 1 + PHI
# time comparisons are on a float grid (t = t0 + k dt): a nanosecond of slack
_EPS_S = 1e-9


class NavStatus(IntEnum):
    """What :meth:`NavGate.check` found in one sample."""

    OK = 0
    NO_DATA = 1
    INVALID = 2
    NONFINITE = 3
    STALE = 4
    OUT_OF_ENVELOPE = 5


STATUS_NAMES = tuple(s.name.lower() for s in NavStatus)


class NavPhase(IntEnum):
    """Where the gate is in a dropout."""

    OK = 0
    COAST = 1
    TIMEOUT = 2


PHASE_NAMES = tuple(p.name.lower() for p in NavPhase)

# bits of NavGate.envelope_bits: which envelope limit the last sample broke
ENV_MACH, ENV_ALTITUDE, ENV_ALPHA, ENV_BANK, ENV_CLAMP = 1, 2, 4, 8, 16
ENVELOPE_BIT_NAMES = ("mach", "altitude", "alpha", "bank", "clamp")


def envelope_names(bits: int) -> list[str]:
    """Names of the envelope limits set in ``bits`` (:attr:`NavGate.envelope_bits`)."""
    return [n for i, n in enumerate(ENVELOPE_BIT_NAMES) if bits & (1 << i)]


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class Envelope:
    """Where the aero tables have data, and the bank limit (SI, radians).

    The vehicle's one envelope: the nav gate, the pre-arm checks
    (:mod:`flightsw.prearm`) and the mission check (:mod:`flightsw.mission_check`)
    all read it.
    """

    mach_min: float
    mach_max: float
    altitude_min_m: float
    altitude_max_m: float
    alpha_min_rad: float
    alpha_max_rad: float
    bank_max_rad: float
    source: str = ""
    #: a hold is never entered closer than these to the altitude and Mach limits
    #: (:func:`flightsw.mission_check.hold_inside_envelope`)
    hold_altitude_margin_m: float = 0.0
    hold_mach_margin: float = 0.0


@dataclass(frozen=True)
class NavGateConfig:
    source: str
    stale_s: float
    coast_s: float
    timeout_s: float
    action: str
    recover_samples: int
    clamp_mask: int  # nav[NAV_CLAMP] bits that count as out of the envelope
    envelope: Envelope


def _vehicle_path(path: str | Path | None) -> Path:
    return config_dir() / "vehicle.yaml" if path is None else Path(path)




def parse_envelope(data: dict[str, Any], path: str | Path = "<dict>") -> Envelope:
    """Validate the top-level ``envelope:`` section of a vehicle config mapping."""
    sec = Section(data, path).section("envelope")
    sec.only(("mach_min", "mach_max", "altitude_min_m", "altitude_max_m",
              "alpha_min_deg", "alpha_max_deg", "bank_max_deg", "hold_margin"))
    m0, m1 = sec.ordered("mach_min", "mach_max", positive=True)
    h0, h1 = sec.ordered("altitude_min_m", "altitude_max_m", min=-500.0)
    a0, a1 = sec.ordered("alpha_min_deg", "alpha_max_deg", DEG, min=-90.0, max=90.0)
    bank = sec.float("bank_max_deg", positive=True, max=90.0) * DEG
    hm = sec.section("hold_margin")
    hm.only(("altitude_m", "mach"))
    dh = hm.float("altitude_m", min=0.0, max=0.25 * (h1 - h0))
    dm = hm.float("mach", min=0.0, max=0.25 * (m1 - m0))
    return Envelope(mach_min=m0, mach_max=m1, altitude_min_m=h0, altitude_max_m=h1,
                    alpha_min_rad=a0, alpha_max_rad=a1, bank_max_rad=bank, source=str(path),
                    hold_altitude_margin_m=dh, hold_mach_margin=dm)


def parse_navgate_config(data: dict[str, Any], path: str | Path = "<dict>") -> NavGateConfig:
    """Validate the ``navgate:`` section (and the ``envelope:`` it checks against)."""
    sec = Section(data, path).section("navgate")
    sec.only(("stale_s", "coast_s", "timeout_s", "action", "recover_samples",
                      "clamp_bits"))
    stale = sec.float("stale_s", positive=True)
    coast = sec.float("coast_s", positive=True)
    timeout = sec.float("timeout_s", positive=True)
    if coast > timeout:
        raise ConfigError(path, sec._key("coast_s"), f"must be <= timeout_s ({timeout} s)")
    if stale >= timeout:
        raise ConfigError(path, sec._key("stale_s"), f"must be < timeout_s ({timeout} s)")
    bits = sec.data.get("clamp_bits")
    if not isinstance(bits, list) or not all(isinstance(b, str) for b in bits):
        raise ConfigError(path, sec._key("clamp_bits"),
                          f"expected a list of names from {CLAMP_BIT_NAMES}, got {bits!r}")
    mask = 0
    for i, b in enumerate(bits):
        if b not in CLAMP_BIT_NAMES:
            raise ConfigError(path, sec._key(f"clamp_bits[{i}]"),
                              f"unknown clamp bit {b!r}; expected one of {CLAMP_BIT_NAMES}")
        mask |= 1 << CLAMP_BIT_NAMES.index(b)
    return NavGateConfig(
        source=str(path), stale_s=stale, coast_s=coast, timeout_s=timeout,
        action=sec.str("action", choices=ACTIONS),
        recover_samples=sec.int("recover_samples", min=1),
        clamp_mask=mask, envelope=parse_envelope(data, path))


def load_envelope(path: str | Path | None = None) -> Envelope:
    """The ``envelope:`` section of ``config/vehicle.yaml`` (or ``path``).

    Raises
    ------
    ConfigError
        Missing or malformed; the message names the file and the key.
    """
    p = _vehicle_path(path)
    return parse_envelope(load_yaml(p), p)


def load_navgate_config(path: str | Path | None = None) -> NavGateConfig:
    """The ``navgate:`` and ``envelope:`` sections of ``config/vehicle.yaml`` (or ``path``)."""
    p = _vehicle_path(path)
    return parse_navgate_config(load_yaml(p), p)


# --------------------------------------------------------------------------- propagation


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def propagate_nav(last_nav: np.ndarray, dt: float, out: np.ndarray,
                  attitude_horizon_s: float = math.inf) -> np.ndarray:
    """The nav vector ``dt`` seconds after ``last_nav``, kinematically, into ``out``.

    Body velocity and body rates are held; attitude follows the rates and
    position the velocity through the attitude, both exactly (no step size):
    with constant body rates ``w`` the attitude is ``R(t) = R0 exp([w]x t)``
    (rotation about a body-fixed axis) and the position

    .. math:: x(t) = x_0 + R_0 \\left(t I + \\frac{1 - \\cos\\theta t}{\\theta^2} [w]_\\times
              + \\frac{\\theta t - \\sin\\theta t}{\\theta^3} [w]_\\times^2\\right) v,
              \\qquad \\theta = |w|.

    Constant velocity and attitude give a straight line; a constant yaw rate
    in level flight a heading ramp and a circular arc.

    Parameters
    ----------
    last_nav
        The last good sample (:mod:`src_common.state` layout). Not modified.
    dt
        Seconds to propagate (>= 0).
    out
        (N_NAV,) output; may not be ``last_nav``.
    attitude_horizon_s
        Attitude is propagated for at most this long; after it the attitude
        is held and the position continues in a straight line along the
        velocity at the horizon.

    Returns
    -------
    ndarray
        ``out``: time advanced by ``dt``, position, altitude (``-Ze``
        offset) and Euler angles propagated (roll and heading continuous
        with ``last_nav``, not wrapped), every other field copied.
    """
    out[:] = last_nav
    if dt <= 0.0:
        return out
    x0 = NAV_T + 1
    u, v, w = last_nav[x0 + 3], last_nav[x0 + 4], last_nav[x0 + 5]
    phi, th, psi = last_nav[x0 + 6], last_nav[x0 + 7], last_nav[x0 + 8]
    p, q, r = last_nav[x0 + 9], last_nav[x0 + 10], last_nav[x0 + 11]
    h = dt if dt < attitude_horizon_s else attitude_horizon_s
    # body -> NED, 3-2-1 Euler (thesis (4.2)-(4.4))
    cph, sph, cth, sth, cps, sps = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                                    math.cos(psi), math.sin(psi))
    r00, r01, r02 = cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps
    r10, r11, r12 = cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps
    r20, r21, r22 = -sth, sph * cth, cph * cth
    # exp([w]x h) = I + a [w]x + b [w]x^2, integral_0^h = h I + b [w]x + c [w]x^2
    th2 = p * p + q * q + r * r
    ang = math.sqrt(th2) * h
    if ang < 1e-4:
        # series (relative error of the truncation below 1e-16 at this angle)
        a = h * (1.0 - th2 * h * h / 6.0)
        b = h * h * (0.5 - th2 * h * h / 24.0)
        c = h * h * h * (1.0 / 6.0 - th2 * h * h / 120.0)
    else:
        wn = math.sqrt(th2)
        a = math.sin(ang) / wn
        b = (1.0 - math.cos(ang)) / th2
        c = (ang - math.sin(ang)) / (th2 * wn)
    # w x v and w x (w x v)
    c1x, c1y, c1z = q * w - r * v, r * u - p * w, p * v - q * u
    c2x, c2y, c2z = q * c1z - r * c1y, r * c1x - p * c1z, p * c1y - q * c1x
    bx = h * u + b * c1x + c * c2x
    by = h * v + b * c1y + c * c2y
    bz = h * w + b * c1z + c * c2z
    dn = r00 * bx + r01 * by + r02 * bz
    de = r10 * bx + r11 * by + r12 * bz
    dd = r20 * bx + r21 * by + r22 * bz
    # E = I + a [w]x + b [w]x^2 ([w]x^2 = w w^T - |w|^2 I); R = R0 E
    e00, e11, e22 = 1.0 + b * (p * p - th2), 1.0 + b * (q * q - th2), 1.0 + b * (r * r - th2)
    e01, e10 = -a * r + b * p * q, a * r + b * p * q
    e02, e20 = a * q + b * p * r, -a * q + b * p * r
    e12, e21 = -a * p + b * q * r, a * p + b * q * r
    n00 = r00 * e00 + r01 * e10 + r02 * e20
    n10 = r10 * e00 + r11 * e10 + r12 * e20
    n20 = r20 * e00 + r21 * e10 + r22 * e20
    n21 = r20 * e01 + r21 * e11 + r22 * e21
    n22 = r20 * e02 + r21 * e12 + r22 * e22
    rest = dt - h
    if rest > 0.0:
        # straight on along the velocity at the horizon: (R0 E) v
        n01 = r00 * e01 + r01 * e11 + r02 * e21
        n02 = r00 * e02 + r01 * e12 + r02 * e22
        n11 = r10 * e01 + r11 * e11 + r12 * e21
        n12 = r10 * e02 + r11 * e12 + r12 * e22
        dn += rest * (n00 * u + n01 * v + n02 * w)
        de += rest * (n10 * u + n11 * v + n12 * w)
        dd += rest * (n20 * u + n21 * v + n22 * w)
    out[NAV_T] = last_nav[NAV_T] + dt
    out[x0 + XN] = last_nav[x0 + XN] + dn
    out[x0 + XN + 1] = last_nav[x0 + XN + 1] + de
    out[x0 + ZE] = last_nav[x0 + ZE] + dd
    out[NAV_ALT] = last_nav[NAV_ALT] - dd
    s = -n20
    th_new = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    out[x0 + PHI] = phi + _wrap(math.atan2(n21, n22) - phi)
    out[x0 + PHI + 1] = th_new
    out[x0 + PSI] = psi + _wrap(math.atan2(n10, n00) - psi)
    return out


# --------------------------------------------------------------------------- gate


_OK, _NO_DATA, _INVALID, _NONFINITE, _STALE, _OOE = (int(s) for s in NavStatus)
_STATUS = tuple(NavStatus)
_P_OK, _P_COAST, _P_TIMEOUT = (int(p) for p in NavPhase)
_PHASE = tuple(NavPhase)


class NavGate:
    """Per-tick nav checks and the dropout state machine (pure: time is an argument).

    Parameters
    ----------
    config
        ``load_navgate_config()`` by default.

    Attributes
    ----------
    status : NavStatus
        The last sample's status.
    phase : NavPhase
        ``OK``, ``COAST`` or ``TIMEOUT``.
    dropout_s : float
        Time since the last good sample before the dropout (0 in ``OK``).
    nav_for_control : ndarray
        What the chain, telemetry and the record should read this tick: the
        live sample in ``OK`` (the array passed to :meth:`check`, valid like
        the HAL's buffer until the next read), else the propagated last good
        sample (the gate's own buffer).
    hold_outputs : bool
        The chain must hold its last good commands: no controller or
        integrator update (``COAST``, ``TIMEOUT``).
    action_due : bool
        True on the one check that entered ``TIMEOUT`` from a flight on good
        data: take :attr:`action`.
    resumed : bool
        True on the one check that ended a dropout (back to ``OK``).
    envelope_bits : int
        ``ENV_*`` bits of the last accepted sample (0 inside the envelope).
    counts : list[int]
        Samples seen per :class:`NavStatus` (the rejected ones are the
        dropout statuses).
    dropouts, timeouts, recoveries : int
        Dropouts started, timeouts reached, dropouts ended by good data.
    """

    def __init__(self, config: NavGateConfig | None = None):
        self.reconfigure(config if config is not None else load_navgate_config())
        self._base = np.zeros(N_NAV)  # last good sample: what is propagated
        self._pred = np.zeros(N_NAV)  # the propagated sample
        self._src: np.ndarray | None = None  # the buffer _head views
        self._head: np.ndarray | None = None
        self.counts = [0] * len(NavStatus)
        self.dropouts = 0
        self.timeouts = 0
        self.recoveries = 0
        self.out_of_envelope = 0  # accepted samples outside the envelope
        self.reset()

    def reconfigure(self, cfg: NavGateConfig) -> None:
        """Use new settings (a ground parameter change: between ticks). The gate's
        state (phase, counters, the last good sample) is kept."""
        self.cfg = cfg
        env = cfg.envelope
        self.action = cfg.action
        self._stale = cfg.stale_s + _EPS_S
        self._timeout = cfg.timeout_s - _EPS_S
        self._horizon = cfg.coast_s
        self._recover_n = cfg.recover_samples
        self._clamp_mask = cfg.clamp_mask
        self._m0, self._m1 = env.mach_min, env.mach_max
        self._h0, self._h1 = env.altitude_min_m, env.altitude_max_m
        self._a0, self._a1 = env.alpha_min_rad, env.alpha_max_rad
        self._bank = env.bank_max_rad

    def reset(self) -> None:
        """Back to the start-up state (no good sample yet); counters are kept."""
        self.status = NavStatus.NO_DATA
        self.phase = NavPhase.TIMEOUT
        self.dropout_s = math.inf
        self.hold_outputs = True
        self.action_due = False
        self.resumed = False
        self.envelope_bits = 0
        self._pred[:] = 0.0
        self.nav_for_control = self._pred
        self._ever_good = False
        self._t_good = -math.inf  # sample time of the last good sample in OK
        self._t_base = -math.inf  # sample time of self._base
        self._stamp = math.nan  # last nav[NAV_T] seen advancing
        self._t_stamp = -math.inf  # when it last advanced (sample time)
        self._good_run = 0
        self._advanced = False

    @property
    def ever_good(self) -> bool:
        """A good sample has been seen since construction or :meth:`reset`."""
        return self._ever_good

    @property
    def rejected(self) -> int:
        """Samples rejected (dropout statuses) so far."""
        c = self.counts
        return c[_NO_DATA] + c[_INVALID] + c[_NONFINITE] + c[_STALE]

    # ------------------------------------------------------------------ tick
    def _classify(self, nav: np.ndarray | None, t: float, hal_valid: bool,
                  hal_age_s: float) -> int:
        if nav is None or not math.isfinite(hal_age_s):
            return _NO_DATA
        if hal_age_s > self._stale:
            return _STALE
        if not hal_valid:
            return _INVALID
        if nav is not self._src:
            if nav.shape != (N_NAV,):
                raise ValueError(f"nav vector must have shape ({N_NAV},), got {nav.shape}")
            self._src = nav
            self._head = nav[:_N_FINITE]
        clamp = float(nav[NAV_CLAMP])
        if not math.isfinite(float(self._head.sum())) or not math.isfinite(clamp):
            return _NONFINITE
        stamp = float(nav[NAV_T])
        if stamp != self._stamp:
            self._stamp = stamp
            self._t_stamp = t - hal_age_s
            self._advanced = True
        elif t - self._t_stamp > self._stale:
            return _STALE
        bits = 0
        m = float(nav[NAV_MACH])
        if not self._m0 <= m <= self._m1:
            bits |= ENV_MACH
        h = float(nav[NAV_ALT])
        if not self._h0 <= h <= self._h1:
            bits |= ENV_ALTITUDE
        a = float(nav[NAV_ALPHA])
        if not self._a0 <= a <= self._a1:
            bits |= ENV_ALPHA
        if abs(float(nav[_I_PHI])) > self._bank:
            bits |= ENV_BANK
        if clamp != 0.0 and int(clamp) & self._clamp_mask:
            bits |= ENV_CLAMP
        self.envelope_bits = bits
        return _OOE if bits else _OK

    def check(self, nav: np.ndarray | None, t: float, hal_valid: bool,
              hal_age_s: float) -> NavStatus:
        """Classify this tick's sample and advance the dropout state machine.

        Parameters
        ----------
        nav
            The HAL's nav vector (``hal.read_nav()``), or None.
        t
            Flight-software time of this tick (HAL time), s.
        hal_valid, hal_age_s
            ``hal.nav_valid()`` and ``hal.nav_age_s()``.
        """
        self._advanced = False
        st = self._classify(nav, t, hal_valid, hal_age_s)
        self.counts[st] += 1
        self.status = _STATUS[st]
        self.action_due = False
        self.resumed = False
        good = st == _OK or st == _OOE
        if good and st == _OOE:
            self.out_of_envelope += 1
        phase = self.phase
        if phase == _P_OK:
            if good:
                self._accept(nav)
                return self.status
            # a dropout starts
            self.dropouts += 1
            self.phase = NavPhase.COAST
            self.hold_outputs = True
            self._good_run = 0
        elif good:
            self._good_run += 1
            if self._advanced:
                # a good sample during a dropout: the best base for the prediction
                self._base[:] = nav
                self._t_base = self._t_stamp
            if not self._ever_good or self._good_run >= self._recover_n:
                if self._ever_good:
                    self.recoveries += 1
                    self.resumed = True
                self.phase = NavPhase.OK
                self.hold_outputs = False
                self._accept(nav)
                return self.status
        else:
            self._good_run = 0
        if self._ever_good:
            self.dropout_s = t - self._t_good
            if self.phase == _P_COAST and self.dropout_s >= self._timeout:
                self.phase = NavPhase.TIMEOUT
                self.timeouts += 1
                self.action_due = True
            self.nav_for_control = propagate_nav(self._base, t - self._t_base, self._pred,
                                                 self._horizon)
        return self.status

    def _accept(self, nav: np.ndarray) -> None:
        self._ever_good = True
        self.dropout_s = 0.0
        self.nav_for_control = nav
        if self._advanced:
            self._base[:] = nav
            self._t_base = self._t_stamp
        # a dropout's clock runs from the last good sample whose stamp advanced
        self._t_good = self._t_stamp
