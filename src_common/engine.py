"""The engine's steady-state map, shared by the simulator and the flight software.

Full-throttle thrust against density (``T_SL (rho / rho_SL) ** n``) and the
steady thrust of a throttle setting; the lag, the step and the forces are
the simulator's (:mod:`sim.engine`, where the model and its sources are
described). The flight software uses the map for its throttle feed-forward.
Kernels take a flat parameter array (:func:`engine_params`) so numba code can
call them without dataclasses.
"""

from __future__ import annotations

import numpy as np

from src_common.atmosphere import RHO_SL
from src_common.config import EngineConfig
from src_common.jit import njit

# Index constants into the engine parameter array.
P_THRUST_SL, P_TAU, P_LAPSE, P_OFFSET_Z, P_IDLE, P_RHO_SL = range(6)
N_ENGINE_PARAMS = 6


def engine_params(cfg: EngineConfig, rho_sl: float = RHO_SL) -> np.ndarray:
    """Pack an :class:`~src_common.config.EngineConfig` into the kernels' parameter array.

    Parameters
    ----------
    cfg : EngineConfig
        Airframe engine section.
    rho_sl : float
        Sea-level density that ``T_SL`` refers to (USSA-1976, 1.225 kg/m^3).

    Returns
    -------
    ndarray, shape (6,)
        ``[T_SL, tau, n, dz, idle, rho_SL]``, indexed by the ``P_*`` constants.
    """
    p = np.empty(N_ENGINE_PARAMS)
    p[P_THRUST_SL] = cfg.max_static_thrust_N
    p[P_TAU] = cfg.time_constant_s
    p[P_LAPSE] = cfg.lapse_exponent
    p[P_OFFSET_Z] = cfg.thrust_offset_z_m
    p[P_IDLE] = cfg.idle_throttle
    p[P_RHO_SL] = rho_sl
    return p


@njit
def max_thrust(rho: float, params: np.ndarray) -> float:
    """Full-throttle steady thrust at density ``rho`` (N)."""
    return params[P_THRUST_SL] * (rho / params[P_RHO_SL]) ** params[P_LAPSE]


@njit
def thrust_command(throttle: float, rho: float, params: np.ndarray) -> float:
    """Steady thrust the engine settles to at this throttle and density (N)."""
    th = throttle
    if th < params[P_IDLE]:
        th = params[P_IDLE]
    elif th > 1.0:
        th = 1.0
    return th * max_thrust(rho, params)
