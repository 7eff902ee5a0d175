"""Turbofan: first-order thrust lag, density lapse, thrust line below the c.g.

Model (thesis 4.2.4: the Simulink generic turbofan with a 1 s first-order lag
and 3500 N maximum static thrust at sea level)::

    T_max(rho) = T_SL (rho / rho_SL) ** n                 (lapse)
    T_cmd      = clip(throttle, idle, 1) T_max(rho)
    dT/dt      = (T_cmd - T) / tau                        (lag)

Why this lapse: at a fixed corrected spool speed a jet's thrust scales with
the mass flow it swallows, i.e. roughly with density; in the colder air aloft
the same mechanical speed is a higher corrected speed, so thrust falls off
somewhat more slowly than density. Conceptual-design texts fit this as
``sigma ** n`` with n of roughly 0.6-0.8 below the tropopause; 0.7 is the config
default (n = 0 reproduces an altitude-independent engine, n = 1 pure
mass-flow scaling). Mach effects on thrust are not modelled: the thesis gives
no engine data to fit them.

The lag is discretised exactly for a throttle held over the step (zero-order
hold), ``T_{k+1} = T_cmd + (T_k - T_cmd) exp(-dt / tau)``, so the response
does not depend on the step size and is stable for any ``dt``. Within the
step (issue 14) :func:`engine_stages` samples the same solution at ``t``,
``t + dt/2`` and ``t + dt``: the thrust the RK4 stages of the rigid body see.

Forces and moments: thrust acts along body +x on a line ``dz`` below the c.g.
(body +z is down), so ``M = r x F`` has ``M_y = dz * T``: a thrust line below
the c.g. pitches the nose *up*. With the thesis' (5.13) numbers, 4000 N per
unit throttle and 400 N m per unit throttle, ``dz = 0.1 m``.

Kernels take a flat parameter array (see :func:`engine_params`) so they can be
called from other numba code without dataclasses.
"""

from __future__ import annotations

import math

import numpy as np

from src_common.engine import (  # noqa: F401 - the steady map, re-exported for sim
    N_ENGINE_PARAMS,
    P_IDLE,
    P_LAPSE,
    P_OFFSET_Z,
    P_RHO_SL,
    P_TAU,
    P_THRUST_SL,
    engine_params,
    max_thrust,
    thrust_command,
)
from src_common.jit import njit


@njit
def engine_thrust_rate(thrust: float, throttle: float, rho: float, params: np.ndarray) -> float:
    """``dT/dt`` of the lag (N/s), for linearisation; infinite lag speed gives 0."""
    tau = params[P_TAU]
    if tau <= 0.0:
        return 0.0
    return (thrust_command(throttle, rho, params) - thrust) / tau


@njit
def engine_step(thrust: float, throttle: float, rho: float, dt: float,
                params: np.ndarray) -> float:
    """Advance the thrust lag by ``dt`` with the throttle and density held.

    Parameters
    ----------
    thrust : float
        Thrust at the start of the step, N.
    throttle : float
        Throttle command, clipped to ``[idle, 1]``.
    rho : float
        Air density, kg/m^3.
    dt : float
        Step, s.
    params : ndarray
        From :func:`engine_params`.

    Returns
    -------
    float
        Thrust at the end of the step, N (exact solution of the first-order lag;
        ``tau = 0`` means no lag).
    """
    target = thrust_command(throttle, rho, params)
    tau = params[P_TAU]
    if tau <= 0.0:
        return target
    return target + (thrust - target) * math.exp(-dt / tau)


@njit
def engine_stages(thrust: float, throttle: float, rho: float, dt: float,
                  params: np.ndarray, out: np.ndarray) -> float:
    """Advance the thrust lag by ``dt`` and sample it within the step.

    Same arguments as :func:`engine_step`; ``out`` (3,) is overwritten with
    the thrust at ``t``, ``t + dt/2`` and ``t + dt`` (N), the exact lag
    solution with the throttle and density held, for the RK4 stages of the
    rigid body (stage 1 at ``t``, stages 2 and 3 at the middle, stage 4 at
    the end). Returns the end value, bit for bit :func:`engine_step`'s. A
    lag-free engine (``tau = 0``) is at its target over the whole step.
    """
    target = thrust_command(throttle, rho, params)
    tau = params[P_TAU]
    if tau <= 0.0:
        out[0] = target
        out[1] = target
        out[2] = target
        return target
    out[0] = thrust
    out[1] = target + (thrust - target) * math.exp(-0.5 * dt / tau)
    end = target + (thrust - target) * math.exp(-dt / tau)
    out[2] = end
    return end


@njit
def engine_forces(thrust: float, params: np.ndarray, out: np.ndarray) -> None:
    """Body-axis force and moment of the engine about the c.g.

    Parameters
    ----------
    thrust : float
        Current thrust, N.
    params : ndarray
        From :func:`engine_params`.
    out : ndarray, shape (6,)
        Overwritten with ``[X, Y, Z, L, M, N]`` (N, N m): ``X = T`` and
        ``M = dz T`` (nose up for a thrust line below the c.g.).
    """
    out[0] = thrust
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 0.0
    out[4] = params[P_OFFSET_Z] * thrust
    out[5] = 0.0
