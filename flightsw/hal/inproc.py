"""HAL binding with the simulator in the same process (lockstep by construction).

For fast deterministic scenario runs: ``sleep_until(t)`` steps the wrapped
simulator with the latched actuator command until its time reaches ``t``;
``read_nav`` copies its ``nav`` vector. Any object with the
``sim.model.Simulator`` surface (``t``, ``dt``, ``nav``, ``step(u5)``) will do.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .base import Hal, OutputLimits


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
    """

    def __init__(self, sim: Any, limits: OutputLimits | None = None,
                 nav_timeout_s: float = 0.05):
        super().__init__(limits, nav_timeout_s, lockstep=True)
        self.sim = sim
        self.dt = float(sim.dt)
        # What the simulator steps with; _emit only latches it. A force-input
        # simulator (the thesis' 6.1) steps with six forces and moments.
        self._force = bool(getattr(sim, "force_input", False))
        self._u_sim = np.zeros(6) if self._force else self.limits.failsafe.copy()
        self._last_t = float(sim.t)
        self._emit_failsafe()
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
        self._pull()

    def _pull(self) -> None:
        t = float(self.sim.t)
        if t < self._last_t:
            # Someone reset the simulator under us: tell the executive.
            self.reset_count += 1
        self._last_t = t
        np.copyto(self._nav, self.sim.nav)
        self._set_nav_valid(t)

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
