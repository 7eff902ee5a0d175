"""Dryden turbulence against MIL-F-8785C.

Deterministic checks of the discretisation (against scipy's matrix exponential
and Van Loan's integral, and the Dryden correlation function), then
statistical checks of long records against the standard's spectra. The
statistical bars were sized for robustness: at 2^21 samples per record the
sample variance scatters by about 2.5 % and the spectrum, averaged over five
adjacent Welch bins, by about 2.3 %, so the 10 % and 15 % bars sit at 4 and 6
standard deviations. Ten other seeds x 3 axes were checked while writing this:
worst variance error 2.8 %, worst banded spectrum error 7.3 %, worst
step-size comparison 8.8 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_lyapunov
from scipy.signal import welch

from sim.turbulence import VW_A, VW_B, VW_C, DrydenTurbulence, Wind, discrete_vw, load_wind
from src_common.config import ConfigError

FT = 0.3048
KT = 1852.0 / 3600.0
H = 5000.0  # m
V = 200.0  # m/s: Mach 0.62 at 5 km
N = 2**21


# ------------------------------------------------------------------ MIL-F-8785C numbers


def sigma_high_moderate(h_m: float) -> float:
    """Figure 7, 1e-3 exceedance row, linear between its 15000 and 25000 ft points."""
    h_ft = h_m / FT
    assert 15000.0 <= h_ft <= 25000.0
    return (8.0 + (h_ft - 15000.0) / 10000.0 * (6.6 - 8.0)) * FT


def low_altitude(h_ft: float, w20_kt: float) -> tuple[np.ndarray, np.ndarray]:
    d = 0.177 + 0.000823 * h_ft
    sw = 0.1 * w20_kt * KT
    su = sw / d**0.4
    return np.array([su, su, sw]), np.array([h_ft / d**1.2, h_ft / d**1.2, h_ft]) * FT


def dryden_psd_hz(f: np.ndarray, sigma: float, L: float, V: float, axis: int) -> np.ndarray:
    """One-sided PSD per Hz, m^2/s^2/Hz: 2 pi Phi(Omega = 2 pi f / V) / V."""
    x = 2.0 * np.pi * f * L / V
    if axis == 0:
        return sigma**2 * 4.0 * L / V / (1.0 + x * x)
    return sigma**2 * 2.0 * L / V * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


# ------------------------------------------------------------------ intensities, lengths


def test_medium_altitude_intensity_and_scale_length() -> None:
    t = DrydenTurbulence("moderate", 0, 0.01)
    t.step(H, V)
    s = sigma_high_moderate(H)
    assert s == pytest.approx(2.378, abs=1e-3)  # "about 2.4 m/s"
    np.testing.assert_allclose(t.sigma, s, rtol=1e-12)
    np.testing.assert_allclose(t.scale_length, 1750.0 * FT, rtol=1e-12)
    # light and severe rows at 7500 ft (a chart point): 6.7 and 23.6 ft/s
    for level, fps in (("light", 6.7), ("severe", 23.6)):
        s, L = DrydenTurbulence(level, 0, 0.01).params_at(7500.0 * FT)
        np.testing.assert_allclose(s, fps * FT, rtol=1e-12)


@pytest.mark.parametrize("level,w20", [("light", 15.0), ("moderate", 30.0), ("severe", 45.0)])
def test_low_altitude_model_and_blend(level: str, w20: float) -> None:
    t = DrydenTurbulence(level, 0, 0.01)
    for h_ft in (50.0, 300.0, 999.0):
        s, L = t.params_at(h_ft * FT)
        s_ref, L_ref = low_altitude(h_ft, w20)
        np.testing.assert_allclose(s, s_ref, rtol=1e-12)
        np.testing.assert_allclose(L, L_ref, rtol=1e-12)
    # 1000-2000 ft: linear between the low model at 1000 ft and the high at 2000 ft
    s_lo, L_lo = low_altitude(1000.0, w20)
    s_hi, L_hi = t.params_at(2000.0 * FT)
    np.testing.assert_allclose(L_hi, 1750.0 * FT)
    s_mid, L_mid = t.params_at(1250.0 * FT)
    np.testing.assert_allclose(s_mid, 0.75 * s_lo + 0.25 * s_hi, rtol=1e-12)
    np.testing.assert_allclose(L_mid, 0.75 * L_lo + 0.25 * L_hi, rtol=1e-12)
    # continuous across both joins
    for h_ft in (1000.0, 2000.0):
        a, b = t.params_at((h_ft - 1e-6) * FT), t.params_at((h_ft + 1e-6) * FT)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-6)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-6)


def test_none_is_calm() -> None:
    t = DrydenTurbulence("none", 3, 0.01)
    assert np.all(t.sample(1000, H, V) == 0.0)


# ------------------------------------------------------------------ exact discretisation


def test_shaping_filter_is_the_dryden_transverse_form() -> None:
    x = np.geomspace(1e-3, 1e3, 61)
    G = np.array([VW_C @ np.linalg.solve(1j * xi * np.eye(2) - VW_A, VW_B) for xi in x])
    np.testing.assert_allclose(np.abs(G) ** 2, (1 + 3 * x**2) / (1 + x**2) ** 2, rtol=1e-12)
    P = solve_continuous_lyapunov(VW_A, -np.outer(VW_B, VW_B))
    assert VW_C @ P @ VW_C == pytest.approx(1.0, rel=1e-12)  # unit variance


@pytest.mark.parametrize("tau", [1e-4, 3.7e-3, 0.05, 0.8, 4.0])
def test_discrete_model_equals_van_loan(tau: float) -> None:
    Phi, Q = discrete_vw(tau)
    np.testing.assert_allclose(Phi, expm(VW_A * tau), rtol=1e-12, atol=1e-15)
    # Van Loan (1978): expm([[-A, B B^T], [0, A^T]] tau) = [[., F12], [0, F22]],
    # Phi = F22^T, Q = Phi F12.
    M = np.zeros((4, 4))
    M[:2, :2] = -VW_A
    M[:2, 2:] = np.outer(VW_B, VW_B)
    M[2:, 2:] = VW_A.T
    F = expm(M * tau)
    Q_ref = F[2:, 2:].T @ F[:2, 2:]
    # (Van Loan's own q00 loses digits to cancellation at small tau: absolute bar)
    np.testing.assert_allclose(Q, Q_ref, rtol=1e-8, atol=1e-16)
    # q00 = int_0^tau s^2 e^-2s ds = tau^3/3 - tau^4/2 + 2 tau^5/5 - ...
    if tau < 1e-3:
        assert Q[0, 0] == pytest.approx(tau**3 / 3 - tau**4 / 2 + 2 * tau**5 / 5, rel=1e-9)


def test_discrete_correlation_is_dryden_correlation() -> None:
    # Transverse Dryden correlation: R_v(r) / sigma^2 = (1 - r / 2L) exp(-r / L).
    P = solve_continuous_lyapunov(VW_A, -np.outer(VW_B, VW_B))
    for s in (0.1, 1.0, 2.5):
        Phi, _ = discrete_vw(s / 10.0)
        R = VW_C @ np.linalg.matrix_power(Phi, 10) @ P @ VW_C
        assert R == pytest.approx((1.0 - s / 2.0) * math.exp(-s), rel=1e-10)


# ------------------------------------------------------------------ statistics


@pytest.fixture(scope="module")
def record_01() -> tuple[np.ndarray, float, float]:
    t = DrydenTurbulence("moderate", 20240601, 0.01)
    y = t.sample(N, H, V)
    return y, float(t.sigma[0]), float(t.scale_length[0])


def _banded_ratio(y: np.ndarray, dt: float, sigma: float, L: float) -> np.ndarray:
    """Welch PSD / analytic, averaged over 5 adjacent bins, 0.035-0.4 Hz (> a decade)."""
    f, P = welch(y, fs=1.0 / dt, nperseg=round(81.92 / dt), axis=0)
    i0 = int(np.searchsorted(f, 0.035))
    sl = slice(i0, i0 + 30)
    assert f[sl][0] < 0.04 and f[sl][-1] > 0.38
    out = np.empty((6, 3))
    for a in range(3):
        out[:, a] = (P[sl, a].reshape(6, 5).mean(1)
                     / dryden_psd_hz(f[sl], sigma, L, V, a).reshape(6, 5).mean(1))
    return out


def test_variance_at_5km_moderate(record_01) -> None:
    y, sigma, _ = record_01
    np.testing.assert_allclose(y.var(axis=0), sigma**2, rtol=0.10)
    np.testing.assert_allclose(y.mean(axis=0), 0.0, atol=0.05 * sigma)


def test_spectrum_matches_dryden(record_01) -> None:
    y, sigma, L = record_01
    np.testing.assert_allclose(_banded_ratio(y, 0.01, sigma, L), 1.0, atol=0.15)


def test_spectrum_independent_of_step_size(record_01) -> None:
    y1, sigma, L = record_01
    t = DrydenTurbulence("moderate", 7, 0.05)
    y5 = t.sample(2 * N // 5, H, V)  # twice the duration: the ratio carries both scatters
    np.testing.assert_allclose(y5.var(axis=0), sigma**2, rtol=0.10)
    r1 = _banded_ratio(y1, 0.01, sigma, L)
    r5 = _banded_ratio(y5, 0.05, sigma, L)
    np.testing.assert_allclose(r5, 1.0, atol=0.15)
    np.testing.assert_allclose(r5 / r1, 1.0, atol=0.15)


def test_statistics_survive_changing_flight_condition() -> None:
    # Normalised states keep unit variance when V and h change: no transient.
    t = DrydenTurbulence("moderate", 11, 0.02)
    parts = [t.sample(2**18, H, v) for v in (100.0, 250.0, 150.0, 220.0)]
    y = np.vstack(parts)
    np.testing.assert_allclose(y.var(axis=0), t.sigma**2, rtol=0.10)


def test_start_from_rest_variance_grows_as_the_markov_process() -> None:
    # u is first-order (Markov, time constant L/V): from rest its ensemble
    # variance is sigma^2 (1 - exp(-2 V t / L)); the stationary start has sigma^2 at once
    n_ens, dt = 1000, 0.05
    ys, yst = [], []
    for seed in range(n_ens):
        t = DrydenTurbulence("moderate", seed, dt, stationary_start=False)
        ys.append(t.sample(80, H, V)[:, 0])
        yst.append(DrydenTurbulence("moderate", seed, dt).sample(1, H, V)[0, 0])
    sigma, L = float(t.sigma[0]), float(t.scale_length[0])
    ys = np.array(ys)
    tk = dt * np.arange(1, 81)
    for k in (int(round(0.25 * L / V / dt)), int(round(0.5 * L / V / dt)), 79):
        expect = sigma**2 * (1.0 - math.exp(-2.0 * V * tk[k] / L))
        # ensemble of 1000: the variance estimate scatters by sqrt(2/1000) = 4.5 %
        assert ys[:, k].var() == pytest.approx(expect, rel=0.15)
    assert np.var(yst) == pytest.approx(sigma**2, rel=0.15)


# ------------------------------------------------------------------ reproducibility


def test_same_seed_same_sequence_and_step_equals_sample() -> None:
    a = DrydenTurbulence("severe", 42, 0.01)
    b = DrydenTurbulence("severe", 42, 0.01)
    n = 5000  # crosses noise-block refills
    seq = np.array([a.step(H + 0.1 * k, V).copy() for k in range(n)])
    seq_b = np.array([b.step(H + 0.1 * k, V).copy() for k in range(n)])
    np.testing.assert_array_equal(seq, seq_b)
    c = DrydenTurbulence("severe", 42, 0.01)
    part = c.sample(1234, H, V)
    rest = np.array([c.step(H, V).copy() for _ in range(3000)])
    d = DrydenTurbulence("severe", 42, 0.01)
    np.testing.assert_array_equal(np.vstack([part, rest]), d.sample(4234, H, V))
    d.reset()
    np.testing.assert_array_equal(d.sample(4234, H, V)[:1234], part)
    e = DrydenTurbulence("severe", 43, 0.01)
    assert not np.allclose(e.sample(100, H, V), part[:100])


# ------------------------------------------------------------------ config


def test_wind_loader(tmp_path) -> None:
    p = tmp_path / "scenario.yaml"
    p.write_text("wind: {north_mps: 5.0, east_mps: -2, down_mps: 0.5}\n"
                 "turbulence: {level: light, seed: 9}\n")
    w = load_wind(p)
    assert w == Wind(5.0, -2.0, 0.5, "light", 9)
    np.testing.assert_array_equal(w.ned, [5.0, -2.0, 0.5])
    assert w.turbulence(0.01).level == "light"
    empty = tmp_path / "calm.yaml"
    empty.write_text("name: calm\n")
    assert load_wind(empty) == Wind()
    bad = tmp_path / "bad.yaml"
    bad.write_text("turbulence: {level: stormy}\n")
    with pytest.raises(ConfigError) as exc:
        load_wind(bad)
    assert "bad.yaml" in str(exc.value) and "turbulence.level" in str(exc.value)
