"""Control-surface actuators: second order, rate- and position-limited (thesis 6.3, B.12).

Surfaces, in the order of ``src_common.state`` (``RUDDER, ELEVON_L, ELEVON_R, FLAP``):
rudder, left elevon, right elevon, wing flap. The throttle is not an actuator
here; its lag lives in :mod:`sim.engine`. The flap is modelled like the other
surfaces, but the jet regime commands it to zero and its limits (0..40 deg)
keep it there.

Continuous model of each surface ("second-order nonlinear actuator" of
Figure B.12), with ``c`` the command clipped to the position limits::

    x'' = wn^2 (c - x) - 2 zeta wn x'      (linear part)
    |x'| <= rate_limit                     (saturating rate integrator)
    lo <= x <= hi                          (hard stops: rate zeroed at a stop)

Discretisation. Each simulator step ``dt`` is cut into an even number ``n`` of
equal sub-steps of ``h = dt / n`` with ``wn h <= 0.1``; on each sub-step the linear part is
advanced by its exact zero-order-hold transition (matrix exponential,
computed once in the constructor), then the limits are applied: the position
increment is clipped to ``rate_limit * h``, the rate to ``rate_limit``, the
position to the stops. Consequences:

* in the linear regime the samples are the exact analytic response, whatever
  ``dt`` and ``n`` (no stability limit: the exact transition of a stable
  system is stable at any step; 40 rad/s at 0.01 s is ``wn dt = 0.4``);
* the state never exceeds a limit, and the position never moves faster than
  the rate limit between two samples, by construction;
* only the instants of entering and leaving saturation carry an O(h) error.

Within the step (issue 14). ``n`` is even so that the step's midpoint, where
RK4 evaluates its two middle stages, is a sub-step boundary:
:meth:`Actuators.step_stages` returns the positions at the start, the middle
and the end of the step (``t``, ``t + dt/2``, ``t + dt``), each a sample of
the same limited sub-step recursion, so the rigid body sees the surfaces move
within the step (:func:`sim.model.rk4_step`) with the limits exact at every
stage. :meth:`Actuators.step` is the same recursion and returns the end.

``mode = "instant"`` replaces all of this by ``x = clip(command)`` (thesis 6.2).

Stuck surfaces (failure injection, issue 11). :meth:`Actuators.stick` freezes a
surface where it is: from then on its position is held and its rate is zero
whatever it is commanded (a jammed linkage or a servo that stopped); the
others are stepped as before. :meth:`Actuators.unstick` frees it (it starts
from rest at the stuck position). :meth:`Actuators.reset` frees every
surface. With nothing stuck the step is the same code, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from src_common.config import ActuatorConfig
from src_common.jit import njit
from src_common.surfaces import (
    N_SURF,
    SURFACES,
    parse_stuck_arg,
    surface_index,
    surface_limits,
)

SURFACE_NAMES = SURFACES
#: the surfaces that can be stuck (:meth:`Actuators.stick`), in surface order
STICKABLE = SURFACE_NAMES
_MAX_WN_H = 0.1  # largest wn * h per sub-step: keeps saturation entry/exit accurate


def parse_stick(text: str) -> tuple[str, float | None]:
    """``SURFACE[@T]`` (:func:`src_common.surfaces.parse_stuck_arg`)."""
    return parse_stuck_arg(text)


def second_order_zoh(wn: float, zeta: float, h: float) -> np.ndarray:
    """Exact zero-order-hold transition of ``x'' = wn^2 (c - x) - 2 zeta wn x'``.

    Returns
    -------
    ndarray, shape (6,)
        ``[p00, p01, p10, p11, g0, g1]`` with ``[x, v]_{k+1} = P [x, v]_k + g c``.
    """
    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, 0] = -wn * wn
    M[1, 1] = -2.0 * zeta * wn
    M[1, 2] = wn * wn
    E = expm(M * h)
    return np.array([E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]])


@njit
def actuator_stages(pos: np.ndarray, rate: np.ndarray, cmd: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, rate_limit: float, zoh: np.ndarray, nsub: int,
                    h: float, stages: np.ndarray) -> None:
    """Advance all surfaces one step in place (realistic mode), sampling the step.

    Parameters
    ----------
    pos, rate : ndarray, shape (n,)
        Positions (rad) and rates (rad/s), updated in place.
    cmd : ndarray, shape (>= n,)
        Commands (rad), held over the step; clipped to ``[lo, hi]``.
    lo, hi : ndarray, shape (n,)
        Position limits, rad.
    rate_limit : float
        Rate limit, rad/s.
    zoh : ndarray, shape (6,)
        Sub-step transition from :func:`second_order_zoh`.
    nsub : int
        Sub-steps per step (even: the midpoint is the end of sub-step
        ``nsub // 2``); ``h`` is the sub-step, s.
    stages : ndarray, shape (3, n)
        Overwritten with the positions at the start, the middle and the end
        of the step.
    """
    p00, p01, p10, p11, g0, g1 = zoh[0], zoh[1], zoh[2], zoh[3], zoh[4], zoh[5]
    dmax = rate_limit * h
    half = nsub // 2
    for i in range(pos.size):
        c = cmd[i]
        if c > hi[i]:
            c = hi[i]
        elif c < lo[i]:
            c = lo[i]
        x = pos[i]
        v = rate[i]
        stages[0, i] = x
        for j in range(nsub):
            if j == half:
                stages[1, i] = x
            xn = p00 * x + p01 * v + g0 * c
            vn = p10 * x + p11 * v + g1 * c
            # rate limit: on the increment (so samples never move faster than the
            # limit) and on the rate state (saturating integrator)
            dx = xn - x
            if dx > dmax:
                dx = dmax
            elif dx < -dmax:
                dx = -dmax
            if vn > rate_limit:
                vn = rate_limit
            elif vn < -rate_limit:
                vn = -rate_limit
            x += dx
            # hard stops: the surface stops dead
            if x >= hi[i]:
                x = hi[i]
                if vn > 0.0:
                    vn = 0.0
            elif x <= lo[i]:
                x = lo[i]
                if vn < 0.0:
                    vn = 0.0
            v = vn
        stages[2, i] = x
        pos[i] = x
        rate[i] = v


@njit
def actuator_step_instant(pos: np.ndarray, rate: np.ndarray, cmd: np.ndarray,
                          lo: np.ndarray, hi: np.ndarray, dt: float) -> None:
    """Instant actuators: ``pos = clip(cmd)``; ``rate`` is the step's finite difference."""
    for i in range(pos.size):
        c = cmd[i]
        if c > hi[i]:
            c = hi[i]
        elif c < lo[i]:
            c = lo[i]
        rate[i] = (c - pos[i]) / dt
        pos[i] = c


# Layout of an :class:`Actuators` buffer (``Actuators.buffer``): its state, limits and
# step parameters in one float array, so that one compiled call (:func:`actuators_advance`,
# also from inside ``sim.model``'s step kernel) takes the whole actuator set as one argument
AB_POS, AB_RATE, AB_LO, AB_HI = 0, 4, 8, 12  # (4,) each
AB_ZOH = 16  # (6,) the sub-step transition
AB_STAGES = 22  # (3, 4) start, middle, end of the last step
AB_STUCK_POS, AB_STUCK = 34, 38  # (4,) each: where stuck, 1.0 when stuck
AB_RATE_LIMIT, AB_H, AB_NSUB, AB_INSTANT, AB_DT, AB_NSTUCK = 42, 43, 44, 45, 46, 47
N_AB = 48


@njit
def actuators_advance(ab: np.ndarray, cmd: np.ndarray) -> None:
    """Advance an actuator buffer (``AB_*`` layout) one step with commands ``cmd``.

    Realistic or instant per the buffer, then the stuck surfaces held; fills
    the stages (start, middle, end). What :meth:`Actuators.step_stages` does.
    """
    pos = ab[AB_POS:AB_POS + N_SURF]
    rate = ab[AB_RATE:AB_RATE + N_SURF]
    lo = ab[AB_LO:AB_LO + N_SURF]
    hi = ab[AB_HI:AB_HI + N_SURF]
    st = ab[AB_STAGES:AB_STAGES + 3 * N_SURF].reshape((3, N_SURF))
    if ab[AB_INSTANT] != 0.0:
        actuator_step_instant(pos, rate, cmd, lo, hi, ab[AB_DT])
        for i in range(N_SURF):
            st[0, i] = pos[i]
            st[1, i] = pos[i]
            st[2, i] = pos[i]
    else:
        actuator_stages(pos, rate, cmd, lo, hi, ab[AB_RATE_LIMIT], ab[AB_ZOH:AB_ZOH + 6],
                        int(ab[AB_NSUB]), ab[AB_H], st)
    if ab[AB_NSTUCK] != 0.0:
        for i in range(N_SURF):
            if ab[AB_STUCK + i] != 0.0:
                p = ab[AB_STUCK_POS + i]
                pos[i] = p
                rate[i] = 0.0
                st[0, i] = p
                st[1, i] = p
                st[2, i] = p


class Actuators:
    """The four control surfaces, stepped at the simulator's ``dt``.

    Parameters
    ----------
    cfg : ActuatorConfig
        ``mode`` ("realistic" or "instant"), natural frequency, damping, rate and
        position limits.
    dt : float
        Step, s. Commands are held over a step.

    Notes
    -----
    :meth:`step`, :meth:`step_stages`, :attr:`position`, :attr:`rate` and
    :attr:`stages` return the same read-only arrays every call (no per-step
    allocation); copy them to keep a history.
    """

    def __init__(self, cfg: ActuatorConfig, dt: float):
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.cfg = cfg
        self.dt = float(dt)
        self.instant = cfg.mode == "instant"
        # every array below is a view of this one buffer (``AB_*`` layout)
        self._buf = ab = np.zeros(N_AB)
        ab[AB_DT] = self.dt
        ab[AB_INSTANT] = 1.0 if self.instant else 0.0
        lo, hi = surface_limits(cfg)
        self.lower = ab[AB_LO:AB_LO + N_SURF]
        self.upper = ab[AB_HI:AB_HI + N_SURF]
        self.lower[:] = lo
        self.upper[:] = hi
        self._zoh = ab[AB_ZOH:AB_ZOH + 6]
        self.set_factors(1.0, 1.0)
        self._pos = ab[AB_POS:AB_POS + N_SURF]
        self._rate = ab[AB_RATE:AB_RATE + N_SURF]
        self.stuck = np.zeros(N_SURF, dtype=np.bool_)  # surfaces held where they stuck
        self.stuck_position = ab[AB_STUCK_POS:AB_STUCK_POS + N_SURF]  # rad, where held
        self._stuck_f = ab[AB_STUCK:AB_STUCK + N_SURF]  # the buffer's copy of ``stuck``
        self._n_stuck = 0
        # start, middle, end of the last step
        self._stages = ab[AB_STAGES:AB_STAGES + 3 * N_SURF].reshape(3, N_SURF)
        self._stages_ro = self._stages.view()
        self._stages_ro.flags.writeable = False
        self._pos_ro = self._pos.view()
        self._pos_ro.flags.writeable = False
        self._rate_ro = self._rate.view()
        self._rate_ro.flags.writeable = False
        self.reset()

    def set_factors(self, rate: float = 1.0, bandwidth: float = 1.0) -> None:
        """Scale the rate limit and the natural frequency (model perturbation).

        ``rate`` multiplies the configured rate limit, ``bandwidth`` the natural
        frequency (the damping ratio is kept; the sub-step count and the
        exact transition are recomputed). 1, 1 is the configured actuator.
        Positions and rates are kept.
        """
        if not (rate > 0.0 and bandwidth > 0.0 and math.isfinite(rate)
                and math.isfinite(bandwidth)):
            raise ValueError(f"actuator factors must be finite and > 0, got rate {rate!r}, "
                             f"bandwidth {bandwidth!r}")
        cfg = self.cfg
        self.rate_limit = float(cfg.rate_limit_rad_s) * rate
        wn = cfg.natural_frequency_rad_s * bandwidth
        self.natural_frequency = wn
        # even, so that the step's midpoint (RK4's middle stages) is a sub-step boundary
        n = max(1, math.ceil(wn * self.dt / _MAX_WN_H - 1e-9))
        self.n_substeps = n + (n & 1)
        self.h = self.dt / self.n_substeps
        self._zoh[:] = second_order_zoh(wn, cfg.damping, self.h)
        ab = self._buf
        ab[AB_RATE_LIMIT] = self.rate_limit
        ab[AB_H] = self.h
        ab[AB_NSUB] = self.n_substeps

    def reset(self, pos: np.ndarray | None = None) -> None:
        """Set positions (rad, clipped to the limits; default zero) and zero rates."""
        if pos is None:
            self._pos[:] = 0.0
        else:
            self._pos[:] = np.asarray(pos, dtype=float)[:N_SURF]
        np.clip(self._pos, self.lower, self.upper, out=self._pos)
        self._stages[:] = self._pos
        self._rate[:] = 0.0
        self.stuck[:] = False
        self._set_n_stuck(0)

    def _set_n_stuck(self, n: int) -> None:
        self._n_stuck = n
        self._stuck_f[:] = self.stuck
        self._buf[AB_NSTUCK] = n

    def stick(self, surface: int | str) -> float:
        """Stick ``surface`` (index or name) at its current position; returns it, rad.

        From the next :meth:`step` on it stays there with zero rate, whatever
        its command. Sticking a stuck surface again keeps its position.
        """
        i = surface_index(surface)
        if not self.stuck[i]:
            self.stuck[i] = True
            self.stuck_position[i] = self._pos[i]
            self._rate[i] = 0.0
            self._set_n_stuck(self._n_stuck + 1)
        return float(self.stuck_position[i])

    def unstick(self, surface: int | str) -> None:
        """Free a stuck surface (it moves again from rest at its stuck position)."""
        i = surface_index(surface)
        if self.stuck[i]:
            self.stuck[i] = False
            self._set_n_stuck(self._n_stuck - 1)

    def step(self, cmd: np.ndarray) -> np.ndarray:
        """Advance one ``dt`` with commands ``cmd`` (rad, surface order; extra
        entries such as the throttle of a 5-vector are ignored).

        Returns
        -------
        ndarray, shape (4,)
            Positions at the end of the step (the read-only :attr:`position`).
            The step's start, middle and end are in :attr:`stages`.
        """
        self.step_stages(cmd)
        return self._pos_ro

    def step_stages(self, cmd: np.ndarray) -> np.ndarray:
        """Advance one ``dt`` like :meth:`step`; returns the positions within the step.

        Returns
        -------
        ndarray, shape (3, 4)
            Positions (rad) at ``t``, ``t + dt/2`` and ``t + dt`` (the read-only
            :attr:`stages`): the surface positions the RK4 stages of the rigid
            body see (stage 1 at ``t``, stages 2 and 3 at the middle, stage 4 at
            the end). Samples of the one limited sub-step recursion, so the rate
            and position limits hold at each. Instant actuators are at the
            clipped command over the whole step (from ``t`` on); a stuck
            surface is at its stuck position at all three.
        """
        actuators_advance(self._buf, cmd)
        return self._stages_ro

    @property
    def buffer(self) -> np.ndarray:
        """The actuators' state and parameters, ``AB_*`` layout (the live array, not a
        copy: for :func:`actuators_advance` in compiled code; do not edit)."""
        return self._buf

    @property
    def stages(self) -> np.ndarray:
        """Positions at the start, middle and end of the last step, rad (3, 4; read-only)."""
        return self._stages_ro

    @property
    def position(self) -> np.ndarray:
        """Surface positions, rad (read-only view, updated in place)."""
        return self._pos_ro

    @property
    def rate(self) -> np.ndarray:
        """Surface rates, rad/s (read-only view, updated in place)."""
        return self._rate_ro
