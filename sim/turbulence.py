"""Dryden turbulence, MIL-F-8785C, translational, body axes (thesis 4.2.2, eq. 4.9).

Spectra (MIL-F-8785C 3.7.2.2; one-sided, per rad/m of spatial frequency W)::

    Phi_u(W) = sigma_u^2 (2 L_u / pi) / (1 + (L_u W)^2)
    Phi_v(W) = sigma_v^2 (L_v / pi) (1 + 3 (L_v W)^2) / (1 + (L_v W)^2)^2
    Phi_w(W) = sigma_w^2 (L_w / pi) (1 + 3 (L_w W)^2) / (1 + (L_w W)^2)^2

and in time at airspeed V, ``Phi(w) = Phi(W = w / V) / V``. Shaping filters
from unit-intensity white noise (thesis 4.9)::

    G_u(s) = sigma_u sqrt(2 L_u / V) / (1 + (L_u / V) s)
    G_v(s) = sigma_v sqrt(L_v / V) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2

Scale lengths and intensities (MIL-F-8785C 3.7.2.3, h in ft):

* low altitude, h < 1000 ft: ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``,
  ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``,
  with the wind speed at 20 ft ``W20`` = 15 / 30 / 45 kt for light / moderate /
  severe; ``h`` is held at 10 ft or above (the formulas degenerate at the ground);
* medium/high altitude, h > 2000 ft: ``L_u = L_v = L_w = 1750 ft``, ``sigma_u =
  sigma_v = sigma_w`` from the probability-of-exceedance chart (Figure 7;
  light 1e-2, moderate 1e-3, severe 1e-5), linear in altitude between the
  chart's points (digitised values as in MIL-HDBK-1797 and the Aerospace
  Blockset);
* 1000-2000 ft: sigma and L linear in altitude between the two models' values
  at 1000 ft and 2000 ft.

The low-altitude components are applied along body axes (the standard aligns
them with the mean wind; the craft flies well above 2000 ft, and the thesis'
block is used the same way).

Discretisation, exact for any step. Time is scaled by ``T = L / V`` so each
filter becomes a fixed unit-variance system driven by unit white noise in
scaled time, and a step ``dt`` becomes ``tau = V dt / L``:

* u: ``x' = -x + sqrt(2) n``; ``x_{k+1} = e^-tau x_k + sqrt(1 - e^-2tau) N(0,1)``;
* v, w: ``A = [[0, 1], [-1, -2]]``, ``B = [0, 1]``, ``C = [1, sqrt(3)]``
  (``C (pI - A)^-1 B = (1 + sqrt(3) p) / (1 + p)^2``); ``Phi = e^{A tau} =
  e^-tau [[1 + tau, tau], [-tau, 1 - tau]]`` (double pole: ``(A + I)^2 = 0``)
  and, the stationary covariance being ``P = I / 4``, the discrete noise
  covariance (what Van Loan's integral gives) is exactly ``Q = P - Phi P Phi^T``;
* output ``u_g = sigma_u x``, ``v_g = sigma_v C x``.

``tau`` is recomputed every step from the current airspeed and altitude, and
the normalised states keep unit variance through any change of ``L``, ``V`` or
``sigma``, so there is no transient when the flight condition changes. The
noise comes from a ``numpy.random.Generator`` (PCG64) in blocks, so a seed
reproduces the sequence exactly, with or without numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from src_common.config import Section, load_yaml
from src_common.jit import njit

FT = 0.3048  # m
KNOT = 1852.0 / 3600.0  # m/s
SQRT3 = math.sqrt(3.0)

LEVELS = ("none", "light", "moderate", "severe")
#: Wind speed at 20 ft for the low-altitude model, knots (MIL-F-8785C 3.7.2.3).
W20_KNOTS = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
#: Probability of exceedance of each level (MIL-F-8785C 3.7.2.3).
EXCEEDANCE = {"light": 1e-2, "moderate": 1e-3, "severe": 1e-5}

# MIL-F-8785C Figure 7, sigma (ft/s) against altitude (ft), one row per
# probability of exceedance 2e-1, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6.
POE_ALT_FT = np.array([500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0,
                       45000.0, 55000.0, 65000.0, 75000.0, 80000.0])
POE_PROBABILITY = np.array([2e-1, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
POE_SIGMA_FPS = np.array([
    [3.2, 2.2, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [4.2, 3.6, 3.3, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0],
    [8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0],
    [11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1],
    [15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1],
    [18.7, 21.5, 28.4, 30.2, 30.7, 31.0, 25.2, 23.1, 17.5, 10.7, 8.4, 7.2],
])

_LOW_FT = 1000.0
_HIGH_FT = 2000.0
_MIN_FT = 10.0
_L_HIGH_FT = 1750.0
_N_NOISE = 5  # normals per step: u 1, v 2, w 2
_BLOCK = 4096  # steps of noise drawn from the Generator at a time


def level_tables(level: str) -> tuple[float, np.ndarray, np.ndarray]:
    """Per-level constants for the kernels.

    Returns
    -------
    w20_mps : float
        Wind speed at 20 ft, m/s.
    poe_alt_m, poe_sigma_mps : ndarray, shape (12,)
        The exceedance chart's altitudes (m) and this level's sigma row (m/s).
    """
    if level not in LEVELS:
        raise ValueError(f"turbulence level must be one of {LEVELS}, got {level!r}")
    alt = POE_ALT_FT * FT
    if level == "none":
        return 0.0, alt, np.zeros_like(alt)
    row = int(np.flatnonzero(POE_PROBABILITY == EXCEEDANCE[level])[0])
    return W20_KNOTS[level] * KNOT, alt, POE_SIGMA_FPS[row] * FT


@njit
def _interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """Piecewise-linear ``fp(x)`` on ascending ``xp``, held beyond the ends."""
    if x <= xp[0]:
        return fp[0]
    n = xp.size
    if x >= xp[n - 1]:
        return fp[n - 1]
    i = 1
    while xp[i] < x:
        i += 1
    t = (x - xp[i - 1]) / (xp[i] - xp[i - 1])
    return fp[i - 1] + t * (fp[i] - fp[i - 1])


@njit
def dryden_params(h_m: float, w20_mps: float, poe_alt_m: np.ndarray,
                  poe_sigma_mps: np.ndarray, sigma: np.ndarray, L: np.ndarray) -> None:
    """Intensities (m/s) and scale lengths (m) at altitude ``h_m``, written into
    ``sigma`` and ``L`` in (u, v, w) order."""
    h_ft = h_m / FT
    if h_ft < _MIN_FT:
        h_ft = _MIN_FT
    if h_ft >= _HIGH_FT:
        # medium/high-altitude model
        su = sw = _interp(h_ft * FT, poe_alt_m, poe_sigma_mps)
        lu = lw = _L_HIGH_FT * FT
    else:
        # low-altitude model, at min(h, 1000 ft) (also the blend's lower end)
        hl = h_ft if h_ft < _LOW_FT else _LOW_FT
        d = 0.177 + 0.000823 * hl
        sw = 0.1 * w20_mps
        su = sw / d**0.4
        lw = hl * FT
        lu = hl / d**1.2 * FT
        if h_ft > _LOW_FT:
            # blended linearly into the high-altitude values over 1000-2000 ft
            sh = _interp(_HIGH_FT * FT, poe_alt_m, poe_sigma_mps)
            lh = _L_HIGH_FT * FT
            f = (h_ft - _LOW_FT) / (_HIGH_FT - _LOW_FT)
            su = su + f * (sh - su)
            sw = sw + f * (sh - sw)
            lu = lu + f * (lh - lu)
            lw = lw + f * (lh - lw)
    sigma[0] = su
    sigma[1] = su
    sigma[2] = sw
    L[0] = lu
    L[1] = lu
    L[2] = lw


@njit
def _vw_transition(tau: float) -> tuple[float, float, float, float, float, float, float]:
    """``Phi`` and the Cholesky factor of ``Q`` of the normalised v/w filter."""
    e = math.exp(-tau)
    f00 = e * (1.0 + tau)
    f01 = e * tau
    f10 = -e * tau
    f11 = e * (1.0 - tau)
    # Q = (I - Phi Phi^T) / 4, written out so that no entry loses digits when tau
    # is small: q01 = tau^2 e^-2tau / 2 exactly, q11 via expm1, and q00 = P(3, 2 tau) / 4 (the
    # regularised incomplete gamma function, ~tau^3 / 3) by its series below 1.
    e2 = e * e
    q01 = 0.5 * tau * tau * e2
    x = 2.0 * tau
    q11 = 0.25 * (-math.expm1(-x) + e2 * x * (1.0 - tau))
    if x < 1.0:
        term = 1.0 / 6.0
        acc = term
        k = 4.0
        while term > 1e-17 * acc:
            term *= x / k
            acc += term
            k += 1.0
        q00 = 0.25 * e2 * x * x * x * acc
    else:
        q00 = 0.25 * (1.0 - e2 * (1.0 + x + 0.5 * x * x))
    if q00 > 0.0:
        l00 = math.sqrt(q00)
        l10 = q01 / l00
        r = q11 - l10 * l10
        l11 = math.sqrt(r) if r > 0.0 else 0.0
    else:  # tau ~ 0 (no airspeed): rounding may leave Q a hair indefinite
        l00 = 0.0
        l10 = 0.0
        l11 = math.sqrt(q11) if q11 > 0.0 else 0.0
    return f00, f01, f10, f11, l00, l10, l11


def discrete_vw(tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition and noise covariance of the normalised v/w filter over ``tau``
    (for tests and analysis; allocates)."""
    f00, f01, f10, f11, l00, l10, l11 = _vw_transition(tau)
    Phi = np.array([[f00, f01], [f10, f11]])
    Lc = np.array([[l00, 0.0], [l10, l11]])
    return Phi, Lc @ Lc.T


#: Normalised continuous v/w filter (scaled time): ``x' = A x + B n``, ``y = C x``.
VW_A = np.array([[0.0, 1.0], [-1.0, -2.0]])
VW_B = np.array([0.0, 1.0])
VW_C = np.array([1.0, SQRT3])


@njit
def dryden_step(x: np.ndarray, noise: np.ndarray, h_m: float, airspeed_mps: float, dt: float,
                w20_mps: float, poe_alt_m: np.ndarray, poe_sigma_mps: np.ndarray,
                sigma: np.ndarray, L: np.ndarray, gust: np.ndarray) -> None:
    """One exact step of the three Dryden filters.

    Parameters
    ----------
    x : ndarray, shape (5,)
        Normalised filter states ``[u, v1, v2, w1, w2]``, updated in place.
    noise : ndarray, shape (5,)
        Independent standard normals for this step.
    h_m, airspeed_mps, dt : float
        Altitude (m), true airspeed (m/s; its magnitude is used), step (s).
    w20_mps, poe_alt_m, poe_sigma_mps
        From :func:`level_tables`.
    sigma, L : ndarray, shape (3,)
        Written with this step's intensities (m/s) and scale lengths (m).
    gust : ndarray, shape (3,)
        Written with the body-axis gust velocity (u, v, w), m/s, at the end of
        the step.
    """
    dryden_params(h_m, w20_mps, poe_alt_m, poe_sigma_mps, sigma, L)
    V = abs(airspeed_mps)
    # u: first order
    tau = V * dt / L[0]
    a = math.exp(-tau)
    x[0] = a * x[0] + math.sqrt(max(0.0, -math.expm1(-2.0 * tau))) * noise[0]
    gust[0] = sigma[0] * x[0]
    # v and w: second order, same form
    for j in range(2):
        i = 1 + 2 * j
        tau = V * dt / L[1 + j]
        f00, f01, f10, f11, l00, l10, l11 = _vw_transition(tau)
        n0 = noise[i]
        n1 = noise[i + 1]
        x0 = f00 * x[i] + f01 * x[i + 1] + l00 * n0
        x1 = f10 * x[i] + f11 * x[i + 1] + l10 * n0 + l11 * n1
        x[i] = x0
        x[i + 1] = x1
        gust[1 + j] = sigma[1 + j] * (x0 + SQRT3 * x1)


@njit
def _dryden_run(x: np.ndarray, noise: np.ndarray, h_m: float, airspeed_mps: float, dt: float,
                w20_mps: float, poe_alt_m: np.ndarray, poe_sigma_mps: np.ndarray,
                sigma: np.ndarray, L: np.ndarray, out: np.ndarray) -> None:
    for k in range(noise.shape[0]):
        dryden_step(x, noise[k], h_m, airspeed_mps, dt, w20_mps, poe_alt_m, poe_sigma_mps,
                    sigma, L, out[k])


class DrydenTurbulence:
    """Seeded Dryden gust generator (MIL-F-8785C), body axes.

    Parameters
    ----------
    level : str
        ``"none"``, ``"light"``, ``"moderate"`` or ``"severe"``.
    seed : int
        Seed of the ``numpy.random.Generator``; the same seed gives the same
        gust sequence for the same flight path.
    dt : float
        Step, s (any: the discretisation is exact).
    stationary_start : bool
        Draw the initial filter state from the stationary distribution (default),
        so statistics hold from the first step; ``False`` starts from calm.

    Notes
    -----
    :meth:`step` returns the same read-only (3,) array every call, overwritten
    by the next call; :attr:`sigma` and :attr:`scale_length` are those of the
    latest step (zeros before the first).
    """

    def __init__(self, level: str, seed: int, dt: float, stationary_start: bool = True):
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.level = level
        self.dt = float(dt)
        self.stationary_start = stationary_start
        self._w20, self._alt, self._sig_row = level_tables(level)
        self._x = np.zeros(_N_NOISE)
        self._noise = np.empty((_BLOCK, _N_NOISE))
        self._k = _BLOCK
        self._gust = np.zeros(3)
        self._sigma = np.zeros(3)
        self._L = np.zeros(3)
        self._gust_ro, self._sigma_ro, self._L_ro = (
            self._read_only(a) for a in (self._gust, self._sigma, self._L))
        self.seed = int(seed)
        self.reset(seed)

    @staticmethod
    def _read_only(a: np.ndarray) -> np.ndarray:
        v = a.view()
        v.flags.writeable = False
        return v

    def reset(self, seed: int | None = None) -> None:
        """Restart the sequence (with ``seed``, or the current seed if None)."""
        if seed is not None:
            self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._k = _BLOCK
        if self.stationary_start:
            # stationary covariance of the normalised states: u 1, v/w I/4
            self._x[:] = self._rng.standard_normal(_N_NOISE) * np.array([1.0, .5, .5, .5, .5])
        else:
            self._x[:] = 0.0
        self._gust[:] = 0.0
        self._sigma[:] = 0.0
        self._L[:] = 0.0

    def _refill(self) -> None:
        self._rng.standard_normal(out=self._noise)
        self._k = 0

    def step(self, h_m: float, airspeed_mps: float) -> np.ndarray:
        """Advance one ``dt`` at altitude ``h_m`` (m) and airspeed (m/s).

        Returns
        -------
        ndarray, shape (3,)
            Body-axis gust velocity (u, v, w), m/s (read-only, reused each call).
        """
        if self._k == _BLOCK:
            self._refill()
        dryden_step(self._x, self._noise[self._k], h_m, airspeed_mps, self.dt, self._w20,
                    self._alt, self._sig_row, self._sigma, self._L, self._gust)
        self._k += 1
        return self._gust_ro

    def sample(self, n: int, h_m: float, airspeed_mps: float) -> np.ndarray:
        """``n`` consecutive steps at a fixed condition, as an (n, 3) array.

        Identical to ``n`` calls of :meth:`step` (same noise, same state after);
        for analysis and tests, it allocates its result.
        """
        out = np.empty((n, 3))
        done = 0
        while done < n:
            if self._k == _BLOCK:
                self._refill()
            m = min(n - done, _BLOCK - self._k)
            _dryden_run(self._x, self._noise[self._k:self._k + m], h_m, airspeed_mps, self.dt,
                        self._w20, self._alt, self._sig_row, self._sigma, self._L,
                        out[done:done + m])
            self._k += m
            done += m
        if n:
            self._gust[:] = out[-1]
        return out

    def params_at(self, h_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Intensities (m/s) and scale lengths (m), (u, v, w), at ``h_m`` (allocates)."""
        s, L = np.zeros(3), np.zeros(3)
        dryden_params(h_m, self._w20, self._alt, self._sig_row, s, L)
        return s, L

    @property
    def gust(self) -> np.ndarray:
        """Latest body-axis gust velocity, m/s (read-only)."""
        return self._gust_ro

    @property
    def sigma(self) -> np.ndarray:
        """Intensities (u, v, w) of the latest step, m/s (read-only)."""
        return self._sigma_ro

    @property
    def scale_length(self) -> np.ndarray:
        """Scale lengths (u, v, w) of the latest step, m (read-only)."""
        return self._L_ro


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class Wind:
    """Steady wind (NED, m/s) and turbulence settings of a scenario."""

    north_mps: float = 0.0
    east_mps: float = 0.0
    down_mps: float = 0.0
    turbulence_level: str = "none"
    turbulence_seed: int = 0

    @property
    def ned(self) -> np.ndarray:
        """Steady wind vector, NED, m/s (allocates)."""
        return np.array([self.north_mps, self.east_mps, self.down_mps])

    def turbulence(self, dt: float) -> DrydenTurbulence:
        """A :class:`DrydenTurbulence` with this scenario's level and seed."""
        return DrydenTurbulence(self.turbulence_level, self.turbulence_seed, dt)


def load_wind(source: Section | str | Path) -> Wind:
    """Read ``wind: {north_mps, east_mps, down_mps}`` and ``turbulence: {level, seed}``.

    Parameters
    ----------
    source : Section or path
        The mapping holding the two (optional) sections, e.g. a scenario file's
        root; a path is read with :func:`src_common.config.load_yaml`. Missing sections
        or keys default to calm air; malformed values raise
        :class:`src_common.config.ConfigError` naming the file and key.
    """
    if not isinstance(source, Section):
        source = Section(load_yaml(source), source)
    w = source.section("wind", required=False)
    t = source.section("turbulence", required=False)
    return Wind(
        north_mps=w.float("north_mps", 0.0),
        east_mps=w.float("east_mps", 0.0),
        down_mps=w.float("down_mps", 0.0),
        turbulence_level=t.str("level", "none", choices=LEVELS),
        turbulence_seed=t.int("seed", 0, min=0),
    )
