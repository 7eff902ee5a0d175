"""HAL binding with the simulator in the same process (lockstep by construction).

For fast deterministic scenario runs: ``sleep_until(t)`` steps the wrapped
simulator with the latched actuator command until its time reaches ``t``;
``read_nav`` copies its ``nav`` vector. Any object with the
``sim.model.Simulator`` surface (``t``, ``dt``, ``nav``, ``step(u5)``) will do.

Sensor errors for campaigns (:mod:`flightsw.campaign`): a delay of the nav
input by a whole number of steps (the sample the flight software reads was
measured ``nav_delay_s`` earlier) and white Gaussian noise on the state and
air data (:data:`NAV_NOISE_CHANNELS`, :func:`nav_noise_sigma`), from its own
seeded generator. Both off by default: the nav is then the simulator's own,
bit for bit.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from src_common.state import (
    N_NAV,
    NAV_ACT,
    NAV_ALPHA,
    NAV_ALT,
    NAV_BETA,
    NAV_MACH,
    NAV_VT,
    NAV_X,
    PHI,
    PSI,
    THETA,
    ZE,
)

from .base import Hal, OutputLimits

_DEG = math.pi / 180.0
_X0 = NAV_X.start
#: the delayed part of the nav vector: time stamp, state, air data and thrust (the
#: INS and air-data suite); the surfaces' feedback and the clamp bits are current
_N_DELAYED = NAV_ACT.start
#: noise channels of the nav input: name (its unit at the edge) -> (nav indices, to SI)
NAV_NOISE_CHANNELS: dict[str, tuple[tuple[int, ...], float]] = {
    "position_m": ((_X0 + 0, _X0 + 1, _X0 + ZE), 1.0),
    "velocity_mps": ((_X0 + 3, _X0 + 4, _X0 + 5), 1.0),
    "attitude_deg": ((_X0 + PHI, _X0 + THETA, _X0 + PSI), _DEG),
    "rate_deg_s": ((_X0 + 9, _X0 + 10, _X0 + 11), _DEG),
    "alpha_deg": ((NAV_ALPHA,), _DEG),
    "beta_deg": ((NAV_BETA,), _DEG),
    "airspeed_mps": ((NAV_VT,), 1.0),
}


def nav_noise_tau(tau: dict[str, float] | None) -> np.ndarray:
    """Correlation times (s, one per nav element; 0 = white) from named channels.

    Raises
    ------
    ValueError
        An unknown channel, or a negative or non-finite time.
    """
    out = np.zeros(N_NAV)
    for name, value in (tau or {}).items():
        if name not in NAV_NOISE_CHANNELS:
            raise ValueError(f"nav noise correlation: unknown channel {name!r}; expected one "
                             f"of {tuple(NAV_NOISE_CHANNELS)}")
        v = float(value)
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"nav noise correlation of {name}: a finite time >= 0 s, "
                             f"got {value!r}")
        out[list(NAV_NOISE_CHANNELS[name][0])] = v
    return out


def nav_noise_sigma(noise: dict[str, float] | np.ndarray | None) -> np.ndarray | None:
    """Standard deviations (SI, one per nav element) from named channels.

    Parameters
    ----------
    noise
        ``{channel: sigma}`` with the channels of :data:`NAV_NOISE_CHANNELS`
        (sigma in the unit the name gives, degrees for angles), or an array of
        ``N_NAV`` standard deviations in SI units, or None (no noise).

    Returns
    -------
    numpy.ndarray or None
        ``(N_NAV,)`` sigmas, or None when every one is zero.

    Raises
    ------
    ValueError
        An unknown channel, or a negative or non-finite sigma.
    """
    if noise is None:
        return None
    if isinstance(noise, np.ndarray):
        sig = np.asarray(noise, dtype=float).reshape(N_NAV).copy()
    else:
        sig = np.zeros(N_NAV)
        for name, value in noise.items():
            if name not in NAV_NOISE_CHANNELS:
                raise ValueError(f"nav noise: unknown channel {name!r}; expected one of "
                                 f"{tuple(NAV_NOISE_CHANNELS)}")
            idx, to_si = NAV_NOISE_CHANNELS[name]
            sig[list(idx)] = float(value) * to_si
    if not np.all(np.isfinite(sig)) or np.any(sig < 0):
        raise ValueError("nav noise: sigmas must be finite and >= 0")
    return sig if np.any(sig > 0) else None


class InprocHal(Hal):
    """Drive a simulator object directly.

    Parameters
    ----------
    sim
        The simulator (``sim.model.Simulator`` or a test double).
    limits
        Command limits and failsafe values (e.g. ``load_sitl_config().limits``).
    nav_timeout_s
        Nav is refreshed on every step, so this only matters to a caller that
        stops stepping.
    nav_noise
        White Gaussian noise on the nav input (:func:`nav_noise_sigma`: named
        channels or ``N_NAV`` SI sigmas); None for none. The altitude gets the
        negative of the down position's noise and the Mach number the airspeed's
        relative noise, so the sample stays consistent.
    nav_delay_s
        Delay of the nav input (the INS and air data: time stamp, state, air
        data, thrust; not the surfaces' feedback), s, rounded to whole
        simulator steps; before the first delayed sample exists the first one
        is repeated.
    noise_seed
        Seed of the noise generator.
    nav_noise_tau_s
        ``{channel: correlation time, s}``: that channel's noise is a
        first-order Gauss-Markov process, ``n+ = a n + sqrt(1 - a^2) sigma w``
        with ``a = exp(-dt / tau)``, of the same standard deviation (drawn from
        its stationary distribution at the first sample). An INS's attitude,
        velocity and position are integrals of its inertial sensors (blended
        with GPS): their errors wander, they do not jump from one sample to the
        next. A channel not named (or 0) stays white, bit for bit as without.
    """

    def __init__(self, sim: Any, limits: OutputLimits | None = None,
                 nav_timeout_s: float = 0.05,
                 nav_noise: dict[str, float] | np.ndarray | None = None,
                 nav_delay_s: float = 0.0, noise_seed: int = 0,
                 nav_noise_tau_s: dict[str, float] | None = None):
        super().__init__(limits, nav_timeout_s, lockstep=True)
        self.sim = sim
        self.dt = float(sim.dt)
        if not (math.isfinite(nav_delay_s) and nav_delay_s >= 0):
            raise ValueError(f"nav delay must be a finite time >= 0 s, got {nav_delay_s!r}")
        self._sigma = nav_noise_sigma(nav_noise)
        self._rng = np.random.default_rng(noise_seed) if self._sigma is not None else None
        if self._sigma is not None:
            self._noise_idx = np.nonzero(self._sigma)[0]
            self._noise_sig = self._sigma[self._noise_idx]
            self._noise = np.zeros(N_NAV)
            tau = nav_noise_tau(nav_noise_tau_s)[self._noise_idx]
            corr = tau > 0.0
            # Gauss-Markov coefficients of the correlated channels (None: all white)
            self._gm_a = (np.where(corr, np.exp(-self.dt / np.where(corr, tau, 1.0)), 0.0)
                          if corr.any() else None)
            if self._gm_a is not None:
                self._gm_b = np.sqrt(1.0 - self._gm_a ** 2)
                self._gm = np.zeros(self._noise_idx.size)
                self._gm_started = False
        elif nav_noise_tau_s:
            nav_noise_tau(nav_noise_tau_s)  # its errors, even with no noise to correlate
        #: the nav input's delay, whole steps
        self.nav_delay_steps = int(round(nav_delay_s / self.dt))
        self._ring = (np.zeros((self.nav_delay_steps + 1, N_NAV))
                      if self.nav_delay_steps else None)
        self._ring_k = 0
        # What the simulator steps with; _emit only latches it. A force-input
        # simulator (the thesis' 6.1) steps with six forces and moments.
        self._force = bool(getattr(sim, "force_input", False))
        self._u_sim = np.zeros(6) if self._force else self.limits.failsafe.copy()
        self._last_t = float(sim.t)
        self._emit_failsafe()
        self._fill_ring()
        self._pull()

    def stick_surface(self, surface: int | str, at_s: float | None = None) -> None:
        """Failure injection: stick a surface of the simulator at its position at
        simulated time ``at_s`` (now by default; ``sim.model.Simulator.stick_surface``)."""
        self.sim.stick_surface(surface, at_s)

    def time_s(self) -> float:
        return float(self.sim.t)

    def perf_counter(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        # Half a step of tolerance: t is a deadline on the executive's grid,
        # the simulator's time an accumulated sum of dt.
        if self.sim.t < self._last_t:
            self._pull()  # reset under us: report it before stepping anywhere
            return
        while self.sim.t < t - 0.5 * self.dt:
            self.sim.step(self._u_sim)
            self._pull()

    def sync(self) -> None:
        """Take the simulator's current state as it is (after a reset by its owner
        before the flight starts): nav, time, and no reset reported."""
        self._last_t = float(self.sim.t)
        self._fill_ring()
        self._pull()

    def _fill_ring(self) -> None:
        if self._ring is not None:
            self._ring[:] = self.sim.nav
            self._ring_k = 0

    def _pull(self) -> None:
        t = float(self.sim.t)
        if t < self._last_t:
            # Someone reset the simulator under us: tell the executive.
            self.reset_count += 1
            self._fill_ring()
        self._last_t = t
        if self._ring is None:
            np.copyto(self._nav, self.sim.nav)
        else:
            # the ring holds the last delay + 1 samples; the slot written now is
            # the one after the oldest
            ring = self._ring
            np.copyto(ring[self._ring_k], self.sim.nav)
            self._ring_k = (self._ring_k + 1) % ring.shape[0]
            np.copyto(self._nav, self.sim.nav)
            self._nav[:_N_DELAYED] = ring[self._ring_k, :_N_DELAYED]
        if self._sigma is not None:
            self._add_noise()
        self._set_nav_valid(t)

    def _add_noise(self) -> None:
        nav, n = self._nav, self._noise
        w = self._noise_sig * self._rng.standard_normal(self._noise_idx.size)
        if self._gm_a is not None:
            g = self._gm
            if self._gm_started:
                g *= self._gm_a
                g += self._gm_b * w
            else:  # the stationary distribution: the first sample is the white one
                g[:] = w
                self._gm_started = True
            w = g
        n[self._noise_idx] = w
        n[NAV_ALT] = -n[_X0 + ZE]
        vt = nav[NAV_VT]
        n[NAV_MACH] = nav[NAV_MACH] * n[NAV_VT] / vt if vt > 0 else 0.0
        nav += n

    def _emit(self, u5: np.ndarray) -> None:
        if self._force:
            self._u_sim[:] = 0.0  # failsafe of a force-input airframe: no force
        else:
            np.copyto(self._u_sim, u5)

    def write_forces(self, tau: np.ndarray) -> None:
        """Command the six body forces and moments of a force-input simulator.

        The thesis' force-input architecture (6.1) flies a virtual airframe
        whose "actuators" are X Y Z (N) and L M N (N m). Disarmed or faulted:
        zero force; a non-finite command latches failsafe.
        """
        if not self._force:
            raise TypeError("write_forces needs a force-input simulator")
        if tau.shape != (6,):
            raise ValueError(f"write_forces: six forces and moments, got shape {tau.shape}")
        if self.in_failsafe:
            self._u_sim[:] = 0.0
            return
        if not math.isfinite(float(tau.sum())):
            self.failsafe("non-finite command")
            self._u_sim[:] = 0.0
            return
        np.copyto(self._u_sim, tau)
