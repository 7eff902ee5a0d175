"""U.S. Standard Atmosphere 1976, lower layers (sea level to 32 km geopotential).

The thesis (4.2.1) uses the Simulink ISA block, which is the 1976 standard below
20 km. The standard defines temperature as piecewise linear in *geopotential*
altitude ``H``; the simulator works in *geometric* altitude ``z`` (height above
mean sea level), so ``isa`` converts first::

    H = r0 z / (r0 + z)                       (USSA-1976 eq. 18)
    T = T_b + L_b (H - H_b)
    p = p_b (T_b / T) ** (g0 M0 / (R* L_b))   (L_b != 0)
    p = p_b exp(-g0 M0 (H - H_b) / (R* T_b))  (L_b == 0)
    rho = p M0 / (R* T),  a = sqrt(gamma R* T / M0)

with the standard's own constants (R* = 8.31432 J/(mol K), M0 = 28.9644 g/mol,
g0 = 9.80665 m/s^2, r0 = 6356766 m, gamma = 1.4). The layer-base pressures are
derived from these constants at import, so they agree with the standard's
printed 22632.06 Pa (11 km) and 5474.889 Pa (20 km) to all seven digits.

Layers used (geopotential): 0-11 km at -6.5 K/km, 11-20 km isothermal,
20-32 km at +1.0 K/km. That covers the craft's 0-12 km envelope and the
thesis' 20 km block limit with margin. Below -5 km (the standard's lower edge)
and above 32 km geopotential the inputs are held at the edge so a diverging
simulation yields finite numbers instead of NaN; the edge is well outside the
flight envelope.
"""

from __future__ import annotations

import math

import numpy as np

from src_common.jit import njit

# --- USSA-1976 constants (Table 2 of the standard)
R_STAR = 8314.32  # J/(kmol K): universal gas constant as the standard defines it
M0 = 28.9644  # kg/kmol: sea-level mean molecular weight
G0 = 9.80665  # m/s^2: standard gravity (defines geopotential)
R0 = 6356766.0  # m: effective earth radius for the geopotential conversion
GAMMA = 1.4
R_AIR = R_STAR / M0  # J/(kg K), 287.0531...
T_SL = 288.15  # K
P_SL = 101325.0  # Pa
RHO_SL = P_SL / (R_AIR * T_SL)  # 1.2250 kg/m^3
A_SL = math.sqrt(GAMMA * R_AIR * T_SL)  # 340.294 m/s

H_MIN = -5000.0  # m geopotential: the standard's lower edge
H_MAX = 32000.0  # m geopotential: top of the third layer

# Layer bases (geopotential), lapse rates, base temperatures.
_H1, _H2 = 11000.0, 20000.0
_L0, _L2 = -0.0065, 0.001  # K/m
_T1 = T_SL + _L0 * _H1  # 216.65 K
_GMR = G0 / R_AIR  # g0 M0 / R*, K/m
_P1 = P_SL * (T_SL / _T1) ** (_GMR / _L0)  # 22632.06 Pa
_P2 = _P1 * math.exp(-_GMR * (_H2 - _H1) / _T1)  # 5474.889 Pa


@njit
def geopotential_altitude(z_m: float) -> float:
    """Geopotential altitude (m') for a geometric altitude ``z_m`` (m)."""
    return R0 * z_m / (R0 + z_m)


@njit
def isa(h_m: float) -> tuple[float, float, float, float]:
    """Standard atmosphere at geometric altitude ``h_m`` (m above mean sea level).

    Parameters
    ----------
    h_m : float
        Geometric altitude, m. Held to -5 km .. 32 km geopotential (about 32.16 km
        geometric).

    Returns
    -------
    T_K, p_Pa, rho, a_mps : float
        Temperature (K), pressure (Pa), density (kg/m^3), speed of sound (m/s).
    """
    H = R0 * h_m / (R0 + h_m)
    if H < H_MIN:
        H = H_MIN
    elif H > H_MAX:
        H = H_MAX
    if H <= _H1:
        T = T_SL + _L0 * H
        p = P_SL * (T_SL / T) ** (_GMR / _L0)
    elif H <= _H2:
        T = _T1
        p = _P1 * math.exp(-_GMR * (H - _H1) / _T1)
    else:
        T = _T1 + _L2 * (H - _H2)
        p = _P2 * (_T1 / T) ** (_GMR / _L2)
    rho = p / (R_AIR * T)
    a = math.sqrt(GAMMA * R_AIR * T)
    return T, p, rho, a


@njit
def _isa_loop(h: np.ndarray, T: np.ndarray, p: np.ndarray, rho: np.ndarray,
              a: np.ndarray) -> None:
    for i in range(h.size):
        T[i], p[i], rho[i], a[i] = isa(h[i])


def isa_array(h_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`isa` (for plots, tables and tests; allocates).

    Parameters
    ----------
    h_m : array_like
        Geometric altitudes, m, any shape.

    Returns
    -------
    T_K, p_Pa, rho, a_mps : ndarray
        Arrays of the shape of ``h_m``.
    """
    h = np.ascontiguousarray(h_m, dtype=float)
    flat = h.reshape(-1)
    out = [np.empty_like(flat) for _ in range(4)]
    _isa_loop(flat, *out)
    T, p, rho, a = (o.reshape(h.shape) for o in out)
    return T, p, rho, a
