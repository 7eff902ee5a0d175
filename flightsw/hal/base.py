"""The hardware abstraction layer interface shared by every binding.

The flight software sees the vehicle only through a :class:`Hal`: a clock
(``time_s``, ``sleep_until``, ``perf_counter``), the navigation vector
(``read_nav`` in the layout of :mod:`src_common.state`, with ``nav_valid`` and
``nav_age_s``) and the actuator outputs (``write_actuators`` in rad and
throttle 0..1, ``failsafe``, ``arm``, ``disarm``).

Output safety lives here, once, rather than in every binding: outputs are at
their failsafe values from construction until :meth:`Hal.arm`, after
:meth:`Hal.disarm`, and from any fault (an explicit :meth:`Hal.failsafe`, a
non-finite command, an output backend error) until the next :meth:`Hal.arm`.
A binding only implements ``_emit`` (put a clipped, safe vector on the wire
or the pins) and its clock and nav source.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from src_common.jit import clip_into
from src_common.state import ACT_NAMES, N_ACT, N_NAV, THROTTLE


class HalError(RuntimeError):
    """An output backend or link failed; the HAL has already gone to failsafe."""


@dataclass(frozen=True)
class OutputLimits:
    """Per-actuator command limits and failsafe values (rad, rad, rad, rad, 0..1)."""

    lo: np.ndarray
    hi: np.ndarray
    failsafe: np.ndarray

    def __post_init__(self) -> None:
        for name in ("lo", "hi", "failsafe"):
            arr = getattr(self, name)
            if arr.shape != (N_ACT,):
                raise ValueError(f"OutputLimits.{name} must have {N_ACT} entries")
        if np.any(self.lo > self.hi):
            raise ValueError("OutputLimits: lo > hi")
        if np.any(self.failsafe < self.lo) or np.any(self.failsafe > self.hi):
            raise ValueError("OutputLimits: failsafe outside [lo, hi]")

    @classmethod
    def default(cls) -> OutputLimits:
        """Wide limits with zero surfaces and idle throttle (tests and fakes)."""
        big = math.pi / 2
        return cls(np.array([-big, -big, -big, -big, 0.0]),
                   np.array([big, big, big, big, 1.0]), np.zeros(N_ACT))


class Hal(ABC):
    """Base class of all HAL bindings.

    Parameters
    ----------
    limits
        Command limits and failsafe values.
    nav_timeout_s
        A navigation sample older than this (HAL time) is not valid.
    lockstep
        True when time is simulated and advances only in ``sleep_until``
        (deterministic bindings); the executive then runs low-rate groups
        inline instead of on worker threads.

    Notes
    -----
    ``read_nav`` returns the HAL's own preallocated buffer; it is valid until
    the next ``sleep_until``/``read_nav``. Copy it to keep it.
    """

    lockstep: bool = False
    #: the nav vector's actuator part measures the surfaces (a simulator, a servo
    #: with position feedback); False: it echoes the commands (the stuck-surface
    #: detector then has nothing to go on and stays off)
    surface_feedback: bool = True

    def __init__(self, limits: OutputLimits | None = None, nav_timeout_s: float = 0.1,
                 lockstep: bool = False):
        self.limits = limits if limits is not None else OutputLimits.default()
        self.nav_timeout_s = float(nav_timeout_s)
        self.lockstep = lockstep
        self._nav = np.zeros(N_NAV)
        self._nav_ok = False
        self._nav_t_rx = -math.inf  # HAL time of the last good sample
        self._out = self.limits.failsafe.copy()  # what is on the outputs now
        self._armed = False
        self._fault = False
        self.failsafe_reason = "startup"
        self.failsafe_count = 0
        self.output_errors = 0
        # Incremented by a binding whose simulation was reset under it
        # (new session, time going backwards); the executive polls it.
        self.reset_count = 0

    # ------------------------------------------------------------------ time
    @abstractmethod
    def time_s(self) -> float:
        """Flight-software time, s (simulated time in lockstep)."""

    @abstractmethod
    def sleep_until(self, t: float) -> None:
        """Return once ``time_s() >= t`` (at once if already past)."""

    @abstractmethod
    def perf_counter(self) -> float:
        """A fine clock for measuring task execution time, s (arbitrary origin)."""

    # ------------------------------------------------------------------- nav
    def read_nav(self) -> np.ndarray:
        """Latest navigation vector, layout of :mod:`src_common.state` (HAL-owned buffer)."""
        self._poll_nav()
        return self._nav

    def _poll_nav(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Pull pending nav input (bindings with an asynchronous source)."""

    def nav_age_s(self) -> float:
        """Age of the latest good navigation sample, s (inf if none yet)."""
        return self.time_s() - self._nav_t_rx

    def nav_valid(self) -> bool:
        """A good sample exists and is no older than ``nav_timeout_s``."""
        return self._nav_ok and self.nav_age_s() <= self.nav_timeout_s

    def _set_nav_valid(self, t_rx: float) -> None:
        self._nav_ok = True
        self._nav_t_rx = t_rx

    def _set_nav_invalid(self) -> None:
        self._nav_ok = False

    # --------------------------------------------------------------- outputs
    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def faulted(self) -> bool:
        """A fault latched the outputs at failsafe (until the next :meth:`arm`)."""
        return self._fault

    @property
    def in_failsafe(self) -> bool:
        """Outputs are held at failsafe (disarmed or a latched fault)."""
        return self._fault or not self._armed

    @property
    def outputs(self) -> np.ndarray:
        """The vector last put on the outputs (read-only view)."""
        v = self._out.view()
        v.flags.writeable = False
        return v

    def arm(self) -> None:
        """Enable commanded outputs; clears a latched fault (an explicit act)."""
        self._fault = False
        self._armed = True

    def disarm(self) -> None:
        self._armed = False
        if not self._fault:
            self.failsafe_reason = "disarmed"  # a latched fault keeps its reason
        self._emit_failsafe()

    def failsafe(self, reason: str = "commanded") -> None:
        """Latch the outputs at their failsafe values until the next :meth:`arm`."""
        if not self._fault:
            self.failsafe_count += 1
            self.failsafe_reason = reason
        self._fault = True
        self._emit_failsafe()

    def write_actuators(self, u5: np.ndarray) -> None:
        """Command the actuators (rad, throttle 0..1), clipped to the limits.

        Disarmed or faulted: the failsafe vector goes out instead. A
        non-finite command latches failsafe.

        Raises
        ------
        HalError
            The backend failed; failsafe was attempted and is latched.
        """
        if self._fault or not self._armed:
            self._emit_failsafe()
            return
        # sum() propagates NaN and inf: one scalar test instead of a mask.
        if u5.shape != (N_ACT,) or not math.isfinite(float(u5.sum())):
            self.failsafe("non-finite command")
            return
        clip_into(u5, self.limits.lo, self.limits.hi, self._out)
        try:
            self._emit(self._out)
        except (OSError, HalError) as exc:
            self.output_errors += 1
            self.failsafe("output error")
            raise HalError(f"actuator output failed: {exc}") from exc

    def _emit_failsafe(self) -> None:
        self._out[:] = self.limits.failsafe
        try:
            self._emit(self._out)
        except (OSError, HalError):
            # Nothing better to do than count it: the outputs we could reach
            # have been written, and the fault stays latched.
            self.output_errors += 1
            self._fault = True

    @abstractmethod
    def _emit(self, u5: np.ndarray) -> None:
        """Put an already clipped, safe vector on the outputs."""

    def close(self) -> None:
        """Release resources; outputs go to failsafe first."""
        self._armed = False
        self._emit_failsafe()


def actuator_index(name: str) -> int:
    """Index of an actuator by its :data:`src_common.state.ACT_NAMES` name."""
    return ACT_NAMES.index(name)


__all__ = ["Hal", "HalError", "OutputLimits", "actuator_index", "THROTTLE"]
