"""The controller interface and what the three architectures share.

Every architecture (:data:`flightsw.control.schedule.ARCHS`) is one class
behind :class:`ControllerBase`; :func:`flightsw.control.factory.make_controller`
picks it from the schedule's ``arch``. A tick is :meth:`ControllerBase.compute`
(scheduled gains and the LQ demand), :meth:`ControllerBase.allocate` (the
demand to the output: forces, or actuator commands inside their limits) and
:meth:`ControllerBase.advance` (the controller's own states over the tick:
integrators, and the servo and engine models of a design that has them).

Shared here: the scheduled lookup, the error state and the integral action.

The error state is taken in the path frame of the reference: the position
error is rotated by the reference heading into along-track and cross-track
components, so gains designed about heading zero apply on any heading and in
the turn.

With a disturbance model in the design (``gust_*`` states, weight sets with
``disturbance: dryden``) the measured gust is fed forward through its gain
columns: the body-axis air-mass velocity is what the inertial velocity and the
air data (airspeed, alpha, beta) disagree on. The gust state is the gust
relative to the air mass the reference moves with, ``gust - gust_ref``:
engaged inside a gust, guidance's capture (:mod:`flightsw.guidance`) starts
the reference moving with the air the aircraft is carried by and hands that
air-mass velocity over as ``gust_ref`` (the chain binds the array), so the
error state and the gust state are both zero at engagement and consistent
(the linear model sees the equilibrium the aircraft is in) while the
reference blends onto its path. ``gust_ref`` is zero outside a capture.

Everything per tick works in preallocated arrays. Actuator vectors at the
interface (``reset``'s ``u_now``, ``u_cmd``, ``u_trim``) are in the contract
order :data:`src_common.state.ACT_NAMES` (rudder, elevon_left, elevon_right,
flap, throttle); a component that needs another order maps inside itself.
"""

from __future__ import annotations

import math

import numpy as np

from flightsw.control.schedule import GainSchedule
from src_common.state import ACT_NAMES

G0 = 9.80665

#: contract index of each actuator (rudder, elevon_left, elevon_right, flap, throttle)
ACT = {name: i for i, name in enumerate(ACT_NAMES)}


def wrap_angle(a: float) -> float:
    """``a`` wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class ControllerBase:
    """Scheduled LQ on the path-frame error state, with integral action.

    Parameters
    ----------
    schedule
        Precomputed :class:`GainSchedule` of the architecture.

    Attributes
    ----------
    s, arch
        The schedule and its architecture.
    K, x_trim, u_trim, tau_trim, B_act
        The scheduled gain, trim state, trim inputs (5, contract order), trim
        forces and moments, and control effectiveness at the last
        :meth:`compute`'s flight condition.
    e, z
        Design state (error, model states, integrators, gust, commands) and
        the integral states (order of ``schedule.integrators``).
    out
        The LQ's output, ``-K e`` (then what :meth:`allocate` makes of it).
    u_cmd
        The actuator commands (5, contract order).
    unmet, saturated, hold_lon, hold_lat
        The demand (6 axes) the allocation left unmet, whether some demand is
        unmet or a bound binds, and whether the altitude (``hold_lon``) or
        cross-track (``hold_lat``) integrator is held (anti-windup).
    gust, gust_ref
        Measured body-axis air-mass velocity and the one the reference moves
        with (guidance's capture; bound in place by the chain).
    """

    def __init__(self, schedule: GainSchedule):
        self.s = schedule
        self.arch = schedule.arch
        m, n = schedule.K.shape[2], schedule.K.shape[3]
        self.n_int = len(schedule.integrators)
        self.K = np.zeros((m, n))
        self._Ks = np.zeros((m, n))
        self.redesigned = False  # True once an online re-design replaced the schedule
        self.x_trim = np.zeros(12)
        self.u_trim = np.zeros(5)
        self.tau_trim = np.zeros(6)
        self.B_act = np.zeros((6, 4))
        self.e = np.zeros(n)
        self.z = np.zeros(self.n_int)
        self.out = np.zeros(m)
        self.u_cmd = np.zeros(5)
        self.saturated = False
        self.hold_lon = False
        self.hold_lat = False
        self.unmet = np.zeros(6)
        self._int_rows = [schedule.integrators.index(k) if k in schedule.integrators else -1
                          for k in ("alt", "xtrack")]
        self.has_gust = "gust_u" in schedule.states
        self.gust = np.zeros(3)
        self.gust_ref = np.zeros(3)

    # ------------------------------------------------------------- interface
    def set_design(self, d) -> None:
        """Use the gain of an online re-design (:mod:`flightsw.control.resolve`).

        Only the gain is replaced: the trim quantities stay the schedule's,
        interpolated continuously, so a new design does not step the trim
        commands (with them replaced too, each re-design kicked the descent by
        metres). Copies into the array the tick reads: nothing allocated.
        """
        self.K[:] = d.K
        self.redesigned = True

    #: the architecture re-allocates around a stuck surface (:meth:`set_stuck`)
    supports_stuck = False

    def set_stuck(self, i: int, position: float | None) -> None:
        """Surface ``i`` (actuator index 0..3) is stuck at ``position`` rad (None: freed).

        Only an architecture with a limit-aware allocator can fly around a
        stuck surface; this one refuses (ValueError, one line).
        """
        raise ValueError(f"architecture {self.arch} cannot re-allocate around a stuck surface "
                         f"(only lq-alloc can)")

    def reset(self, u_now: np.ndarray) -> None:
        """Start from the actuator state ``u_now`` (5, contract order), integrators empty."""
        self.z[:] = 0.0
        self.u_cmd[:] = u_now

    def step(self, x: np.ndarray, alt: float, mach: float, x_ref: np.ndarray,
             gamma_ref: float, dt: float, alpha: float = 0.0, beta: float = 0.0,
             vt: float | None = None) -> np.ndarray:
        """One control tick: :meth:`compute`, :meth:`allocate`, :meth:`advance`."""
        self.compute(x, alt, mach, x_ref, gamma_ref, alpha, beta, vt)
        result = self.allocate(dt)
        self.advance(dt)
        return result

    def compute(self, x: np.ndarray, alt: float, mach: float, x_ref: np.ndarray,
                gamma_ref: float, alpha: float = 0.0, beta: float = 0.0,
                vt: float | None = None) -> np.ndarray:
        """First part of a tick: scheduled gains and the LQ demand ``out = -K e``.

        ``x`` is the measured 12-state and ``x_ref`` the guidance reference in
        the same order (``flightsw.guidance``), ``gamma_ref`` its flight-path
        angle (for a throttle feed-forward); ``alpha``, ``beta`` and the true
        airspeed ``vt`` are the air data (for the gust feed-forward of a design
        with a disturbance model; without ``vt`` the gust is taken as zero).
        """
        self._lookup(alt, mach)
        self._path_error(x, x_ref)
        k = self._model_states(alt, gamma_ref)
        e = self.e
        for i in range(self.n_int):
            e[k + i] = self.z[i]
        k += self.n_int
        if self.has_gust:
            self._gust_states(x, alpha, beta, vt, k)
            k += 3
        self._command_states(k)
        out = self.out
        np.dot(self.K, e, out=out)
        np.negative(out, out=out)
        return out

    def allocate(self, dt: float) -> np.ndarray:
        """Second part of a tick: the demand to the architecture's output."""
        raise NotImplementedError

    def advance(self, dt: float) -> None:
        """Last part of a tick: the integrators over ``dt``.

        Conditional integration (anti-windup): an integrator holds while its
        channel's demand is not delivered (``hold_lon``, ``hold_lat``).
        """
        e = self.e
        if self._int_rows[0] >= 0 and not self.hold_lon:
            self._integrate(self._int_rows[0], -e[2], dt)
        if self._int_rows[1] >= 0 and not self.hold_lat:
            self._integrate(self._int_rows[1], e[1], dt)

    @property
    def output(self) -> np.ndarray:
        """The tick's output: the actuator commands ``u_cmd`` (5, contract order)."""
        return self.u_cmd

    # ------------------------------------------------------------- the parts
    def _lookup(self, alt: float, mach: float) -> None:
        # the scheduled gain straight into K, unless a re-design's gain flies
        self.s.lookup(alt, mach, self._Ks if self.redesigned else self.K, self.x_trim,
                      self.u_trim, self.tau_trim, self.B_act)

    def _path_error(self, x: np.ndarray, x_ref: np.ndarray) -> None:
        e = self.e
        psi_r = x_ref[8]
        c = math.cos(psi_r)
        sn = math.sin(psi_r)
        dn = x[0] - x_ref[0]
        de = x[1] - x_ref[1]
        e[0] = c * dn + sn * de
        e[1] = -sn * dn + c * de
        for i in range(2, 12):
            e[i] = x[i] - x_ref[i]
        e[8] = wrap_angle(e[8])

    def _model_states(self, alt: float, gamma_ref: float) -> int:
        """Fill the design's model states after the 12 errors; returns the next row."""
        return 12

    def _gust_states(self, x: np.ndarray, alpha: float, beta: float, vt: float | None,
                     k: int) -> None:
        e, g = self.e, self.gust
        if vt is None:
            g[:] = 0.0
        else:
            # air-mass velocity in body axes: inertial minus air-relative
            cb = math.cos(beta)
            g[0] = x[3] - vt * cb * math.cos(alpha)
            g[1] = x[4] - vt * math.sin(beta)
            g[2] = x[5] - vt * cb * math.sin(alpha)
        g0 = self.gust_ref
        e[k] = g[0] - g0[0]
        e[k + 1] = g[1] - g0[1]
        e[k + 2] = g[2] - g0[2]

    def _command_states(self, k: int) -> None:
        """Fill the design's last-command states from row ``k`` (none here)."""

    def _integrate(self, i: int, err: float, dt: float) -> None:
        self.z[i] += err * dt
