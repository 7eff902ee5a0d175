"""Stability margins of the ``lq-alloc`` loop as it flies (issue 14, MIL-F-9490D).

The loop is rebuilt as a linear sampled-data system at one flight condition:

Plant (``plant="physical"``, the default)
    The airframe linearised from the simulator (:func:`sim.linearize.linearize`
    about the design trim), the four second-order surface servos and the
    engine's first-order thrust lag, coupled in continuous time and
    discretised with the zero-order hold at the control period: the
    commands are held over a tick and the surfaces and the thrust move
    within it. ``plant="sim-step"`` is the simulator's present step
    (``sim.model.Simulator.step``): the servos and the engine are advanced
    first and their end-of-step positions and thrust held over the RK4 step
    of the rigid body (about half a tick less lag than the physical plant).
    Outputs: the 12-state, the four surface positions and the engine state
    (thrust over full-throttle thrust), what the nav vector carries.

Controller
    :class:`flightsw.control.lq_alloc.LqAllocController` in its unsaturated
    region, as a linear map: the scheduled gain ``K`` of the node, the
    allocator (which returns a feasible LQ command unchanged; the flap stays
    at its trim), the command-rate states of a command-rate design, the
    integrators, and the controller's servo and engine states, from its
    internal models driven by its own commands (``actuator_feedback="model"``,
    the controller today) or from the measured positions and thrust
    (``"measured"``, the option :data:`ACTUATOR_FEEDBACK`). The gust
    feed-forward is zero in calm air (the gust estimate is what the inertial
    and the air-data velocities disagree on; linearised about calm air they
    agree). The gain-schedule interpolation is frozen at the node (its
    derivative along the schedule is left out: see docs/margins.md).

Margins (all at the actuator inputs, the loop broken at the commands):

- loop at a time, the others closed: gain margins up and down (dB) and the
  phase margin (deg) of each input (rudder, elevon_left, elevon_right,
  flap, throttle) and of the symmetric ("pitch") and antisymmetric ("roll")
  elevon combinations; the gain margins are the ends of the interval of
  gains about 1 over which the discrete closed loop stays stable (checked by
  its eigenvalues), the phase margin the least distance of the loop's phase
  from -180 deg where its magnitude is 1;
- the multi-loop disk margin at the input and at the output (balanced,
  skew 0; Seiler, Packard & Gahinet 2020): ``alpha = 1 / max_w mu((S - T)/2)``,
  with the upper bound of ``mu`` from diagonal scaling (a guaranteed margin),
  turned into a gain range ``+-20 log10((2 + alpha) / (2 - alpha))`` dB and a
  phase range ``+-2 atan(alpha / 2)``;
- the delay margin: per loop, the phase margin over its crossover frequency
  (the smallest over the loops and crossovers), and the whole number of
  ticks of delay at every input at once that destabilises the discrete loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

DEG = math.pi / 180.0
#: the actuator inputs, contract order
INPUTS = ("rudder", "elevon_left", "elevon_right", "flap", "throttle")
#: loops reported: the inputs and the elevon combinations (pitch: symmetric, roll: antisymmetric)
LOOPS = ("rudder", "elevon_left", "elevon_right", "flap", "throttle", "pitch", "roll")
PLANTS = ("physical", "sim-step")
#: the plant structure of the simulator in this tree: what the nonlinear checks
#: (:func:`sim_check`, :func:`check_loop`) fly. ``sim.model.Simulator.step``
#: integrates the servos and engine with the rigid body (each RK4 stage at its own
#: time), the physical plant; "sim-step" is the simulator before that (servos and
#: engine advanced first, their end-of-step values held over the RK4 step).
SIM_PLANT = "physical"
#: how the controller gets its servo and engine states: its internal models driven by
#: its own commands (today), or the measured positions and thrust with the rate the
#: backward difference of the measured positions ("measured"), the internal model's
#: rate ("measured-pos") or a measured rate (the nav vector carries none: analysis only)
ACTUATOR_FEEDBACK = ("model", "measured", "measured-pos", "measured-rate")
#: plant outputs: the 12-state, the four surface positions, the engine state
OUTPUTS = ("Xn", "Ye", "Ze", "U", "V", "W", "phi", "theta", "psi", "P", "Q", "R",
           "rudder_pos", "elevon_left_pos", "elevon_right_pos", "flap_pos", "thrust_state",
           "rudder_rate", "elevon_left_rate", "elevon_right_rate", "flap_rate")
N_Y = len(OUTPUTS)
_SERVO = ("rudder", "elevon_left", "elevon_right")


# =========================================================================== margins


@dataclass
class LoopMargins:
    """Loop-at-a-time margins of one SISO loop (the others closed).

    ``gm_up_db``/``gm_down_db``: how far the loop gain can rise / fall (dB,
    both >= 0; ``inf`` when never unstable that way). ``pm_deg``: phase
    margin (``inf`` without a crossover), at ``wc_rad_s``; ``delay_margin_s``:
    the least phase margin over frequency at a crossover.
    """

    gm_up_db: float
    gm_down_db: float
    pm_deg: float
    wc_rad_s: float
    delay_margin_s: float
    w_gm_up_rad_s: float = math.nan
    w_gm_down_rad_s: float = math.nan

    def to_dict(self) -> dict:
        return {k: _num(v) for k, v in self.__dict__.items()}


def _num(v: float) -> float | None:
    """JSON-safe: inf as a large sentinel is not honest; None for inf/NaN."""
    v = float(v)
    return v if math.isfinite(v) else None


def _roots(w: np.ndarray, f: np.ndarray, fun: Callable[[float], float]) -> list[float]:
    """Zeros of ``fun`` bracketed by sign changes of its samples ``f`` on ``w``."""
    from scipy.optimize import brentq

    out = []
    s = np.sign(f)
    for i in np.nonzero(s[:-1] * s[1:] < 0)[0]:
        try:
            out.append(brentq(fun, w[i], w[i + 1], xtol=1e-12 * max(1.0, w[i + 1])))
        except ValueError:
            pass
    for i in np.nonzero(f == 0)[0]:
        out.append(float(w[i]))
    return out


def siso_margins(L: Callable[[float], complex], w: np.ndarray,
                 stable: Callable[[float], bool] | None = None,
                 samples: np.ndarray | None = None) -> LoopMargins:
    """Gain, phase and delay margins of a SISO loop ``L(w)`` (negative feedback).

    Parameters
    ----------
    L
        Frequency response, ``w`` rad/s -> complex (``1 + L = 0`` is the
        boundary of stability).
    w
        Increasing grid over which to look (its ends are candidates too: the
        Nyquist frequency of a sampled loop is where its response is real).
    stable
        ``stable(k)``: the closed loop with the loop gain times ``k`` is
        stable. With it the gain margins are the ends of the stable interval
        about ``k = 1`` (exact: the interval's ends are among the real-axis
        crossings of ``L``); without, the nearest crossings above and below
        1 (right for a loop whose stability changes at every crossing).
    samples
        ``L`` on ``w``, if already computed.
    """
    w = np.asarray(w, float)
    Lw = np.array([L(x) for x in w]) if samples is None else np.asarray(samples)
    # --- gain: where L is real, 1 + k L = 0 at k = -1 / L
    wr = _roots(w, Lw.imag, lambda x: L(x).imag)
    cand = []
    for x in wr + [float(w[0]), float(w[-1])]:
        v = L(x)
        if abs(v.imag) <= 1e-9 * max(1.0, abs(v)) and v.real != 0.0:
            k = -1.0 / v.real
            if k > 0:
                cand.append((k, x))
    cand.sort()
    up = [c for c in cand if c[0] > 1.0]
    down = [c for c in cand if c[0] < 1.0][::-1]
    k_up, w_up = math.inf, math.nan
    k_dn, w_dn = 0.0, math.nan
    if stable is None:
        if up:
            k_up, w_up = up[0]
        if down:
            k_dn, w_dn = down[0]
    else:
        ks = [c[0] for c in up]
        for j, (k, x) in enumerate(up):
            nxt = ks[j + 1] if j + 1 < len(ks) else 2.0 * k
            if not stable(math.sqrt(k * nxt) if nxt > k else k * 1.001):
                k_up, w_up = k, x
                break
        ks = [c[0] for c in down]
        for j, (k, x) in enumerate(down):
            nxt = ks[j + 1] if j + 1 < len(ks) else 0.5 * k
            if not stable(math.sqrt(k * nxt) if nxt < k else k * 0.999):
                k_dn, w_dn = k, x
                break
        else:
            if not stable(1e-6):  # unstable open: the last candidate below is the end
                if down:
                    k_dn, w_dn = down[-1]
    # --- phase: where |L| = 1
    wc = _roots(w, np.abs(Lw) - 1.0, lambda x: abs(L(x)) - 1.0)
    pm, wpm, dm = math.inf, math.nan, math.inf
    for x in wc:
        ph = np.angle(L(x))  # (-pi, pi]
        m = abs(math.pi - abs(ph))  # distance from -180 deg
        if m < pm:
            pm, wpm = m, x
        if x > 0:
            lag = (ph + math.pi) % (2.0 * math.pi)  # extra lag that reaches -180
            dm = min(dm, lag / x)
    return LoopMargins(
        gm_up_db=20.0 * math.log10(k_up) if math.isfinite(k_up) else math.inf,
        gm_down_db=-20.0 * math.log10(k_dn) if k_dn > 0 else math.inf,
        pm_deg=pm / DEG if math.isfinite(pm) else math.inf, wc_rad_s=wpm,
        delay_margin_s=dm, w_gm_up_rad_s=w_up, w_gm_down_rad_s=w_dn)


def disk_alpha_siso(S: complex) -> float:
    """Balanced disk margin at one frequency of a SISO loop: ``1 / |S - 1/2|``."""
    return 1.0 / abs(S - 0.5)


def disk_to_gain_phase(alpha: float) -> tuple[float, float]:
    """Balanced (skew 0) disk margin ``alpha`` as (gain dB, phase deg), each +-.

    ``gain = (2 + alpha) / (2 - alpha)`` (inf for alpha >= 2), ``phase = 2 atan(alpha / 2)``.
    """
    if alpha >= 2.0:
        return math.inf, 2.0 * math.atan(alpha / 2.0) / DEG
    g = (2.0 + alpha) / (2.0 - alpha)
    return 20.0 * math.log10(g), 2.0 * math.atan(alpha / 2.0) / DEG


def mu_upper(M: np.ndarray, d0: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Upper bound of the structured singular value of ``M`` for scalar complex blocks.

    ``min_D sigma_max(D M D^-1)`` over positive diagonal ``D`` (first entry 1),
    by BFGS on the log-scales with the analytic gradient
    ``d sigma / d log d_i = sigma (|u_i|^2 - |v_i|^2)`` (``u``, ``v`` the top
    singular vectors), from ``d0`` (default: Osborne balancing of ``|M|``).
    Returns the bound and the log-scales found.
    """
    from scipy.optimize import minimize

    n = M.shape[0]
    if n == 1:
        return float(abs(M[0, 0])), np.zeros(1)
    if d0 is None:
        A = np.abs(M) + 1e-300
        d = np.zeros(n)
        for _ in range(30):  # Osborne: balance row and column norms of |M|
            for i in range(n):
                r = np.sum(A[i] * np.exp(d[i] - d)) - A[i, i] * 1.0
                c = np.sum(A[:, i] * np.exp(d - d[i])) - A[i, i] * 1.0
                if r > 1e-300 and c > 1e-300:
                    d[i] += 0.5 * math.log(c / r)
        d = np.clip(d - d[0], -30.0, 30.0)
    else:
        d = np.asarray(d0, float).copy()

    def f(p: np.ndarray) -> tuple[float, np.ndarray]:
        dd = np.concatenate([[0.0], p])
        X = np.exp(dd)[:, None] * M * np.exp(-dd)[None, :]
        U, s, Vh = np.linalg.svd(X)
        g = s[0] * (np.abs(U[:, 0]) ** 2 - np.abs(Vh[0]) ** 2)
        return float(s[0]), g[1:]

    r = minimize(f, d[1:], jac=True, method="BFGS", options={"gtol": 1e-6, "maxiter": 60})
    best = min(float(r.fun), float(np.linalg.norm(M, 2)))
    return best, np.concatenate([[0.0], r.x])


def disk_margin(freq_S: Callable[[float], np.ndarray], w: np.ndarray,
                scaled: bool = True, S_w: np.ndarray | None = None) -> tuple[float, float, float]:
    """Multi-loop balanced disk margin ``alpha`` from the sensitivity ``S(w)``.

    ``alpha = 1 / max_w mu((S - T) / 2)`` with ``(S - T)/2 = S - I/2``; ``mu``
    from :func:`mu_upper` (``scaled``) or ``sigma_max`` (unscaled, more
    conservative). ``S_w``: ``S`` on the grid, if already computed. Returns
    ``(alpha, w_worst, alpha_unscaled)``.
    """
    from scipy.optimize import minimize_scalar

    w = np.asarray(w, float)
    if S_w is None:
        S_w = np.array([np.atleast_2d(freq_S(x)) for x in w])
    n = S_w.shape[1]
    Ms = S_w - 0.5 * np.eye(n)[None]
    sig = np.linalg.norm(Ms, 2, axis=(1, 2))
    a_unscaled = 1.0 / float(np.max(sig))
    if not scaled or n == 1:
        return a_unscaled, float(w[int(np.argmax(sig))]), a_unscaled
    # the scaled bound on a coarse grid (warm-started along it), then refined
    # about its largest local maxima
    step = max(1, w.size // 150)
    idx = np.arange(0, w.size, step)
    mu = np.zeros(idx.size)
    d = None
    for k, i in enumerate(idx):
        if sig[i] <= np.max(mu):  # sigma_max bounds mu from above: cannot be the worst
            mu[k] = sig[i]
            d = None
            continue
        mu[k], d = mu_upper(Ms[i], d if d is not None and k % 25 else None)
    peaks = [k for k in range(idx.size)
             if mu[k] >= mu[max(k - 1, 0)] and mu[k] >= mu[min(k + 1, idx.size - 1)]]
    peaks = sorted(peaks, key=lambda k: -mu[k])[:3]
    best, wbest = float(np.max(mu)), float(w[idx[int(np.argmax(mu))]])
    for k in peaks:
        lo, hi = w[idx[max(k - 1, 0)]], w[idx[min(k + 1, idx.size - 1)]]
        if hi <= lo:
            continue

        def neg(x: float) -> float:
            S = np.atleast_2d(freq_S(x))
            return -mu_upper(S - 0.5 * np.eye(n))[0]

        r = minimize_scalar(neg, bounds=(lo, hi), method="bounded",
                            options={"xatol": 1e-5 * hi})
        if -r.fun > best:
            best, wbest = -float(r.fun), float(r.x)
    return 1.0 / best, wbest, a_unscaled


# =========================================================================== the loop


@dataclass
class StateSpace:
    """Discrete ``x+ = A x + B u``, ``y = C x + D u`` at period ``dt``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    def freq(self, w: float) -> np.ndarray:
        z = np.exp(1j * w * self.dt)
        n = self.A.shape[0]
        return self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B) + self.D


@dataclass
class Loop:
    """The loop of one node: plant and controller, and their series connection.

    ``plant``: commands (5) -> outputs (:data:`OUTPUTS`); ``ctrl``: outputs ->
    commands. ``L_in = -ctrl plant`` at the input, ``L_out = -plant ctrl`` at
    the outputs the controller reads (``out_used``).
    """

    plant: StateSpace
    ctrl: StateSpace
    alt_m: float
    mach: float
    weights: str
    info: dict = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return self.plant.dt

    def out_used(self) -> np.ndarray:
        """Indices of the outputs the controller reads (non-zero columns of its input)."""
        used = (np.abs(self.ctrl.B).sum(axis=0) + np.abs(self.ctrl.D).sum(axis=0)) > 0
        return np.nonzero(used)[0]

    def loop_in(self) -> StateSpace:
        """``L_in`` (5 x 5): break at the commands, ``u_ret = -L u``."""
        P, K = self.plant, self.ctrl
        n_p, n_c = P.A.shape[0], K.A.shape[0]
        A = np.zeros((n_p + n_c, n_p + n_c))
        A[:n_p, :n_p] = P.A
        A[n_p:, :n_p] = K.B @ P.C
        A[n_p:, n_p:] = K.A
        B = np.vstack([P.B, np.zeros((n_c, P.B.shape[1]))])
        C = -np.hstack([K.D @ P.C, K.C])
        return StateSpace(A, B, C, np.zeros((C.shape[0], B.shape[1])), self.dt)

    def loop_out(self) -> StateSpace:
        """``L_out`` over the outputs the controller reads: break at the measurements."""
        P, K = self.plant, self.ctrl
        idx = self.out_used()
        Bk = K.B[:, idx]
        Dk = K.D[:, idx]
        Cp = P.C[idx]
        n_p, n_c = P.A.shape[0], K.A.shape[0]
        A = np.zeros((n_p + n_c, n_p + n_c))
        A[:n_p, :n_p] = P.A
        A[:n_p, n_p:] = P.B @ K.C
        A[n_p:, n_p:] = K.A
        B = np.vstack([P.B @ Dk, Bk])
        C = -np.hstack([Cp, np.zeros((Cp.shape[0], n_c))])
        return StateSpace(A, B, C, np.zeros((C.shape[0], B.shape[1])), self.dt)

    def closed(self, G: np.ndarray | None = None, L: StateSpace | None = None) -> np.ndarray:
        """Closed-loop matrix with ``G`` (default I) inserted where ``L`` is broken."""
        L = self.loop_in() if L is None else L
        G = np.eye(L.B.shape[1]) if G is None else G
        return L.A - L.B @ G @ L.C  # u = G u_ret, u_ret = -C x


def loop_basis() -> dict[str, np.ndarray]:
    """Per loop name, the direction ``t`` in command space whose gain is perturbed.

    The perturbation ``u -> (I + (k - 1) t t^+) u`` scales the command's
    component along ``t`` (pitch: the symmetric elevon, roll: the
    antisymmetric one) and leaves the orthogonal complement alone.
    """
    out = {}
    for i, n in enumerate(INPUTS):
        t = np.zeros(5)
        t[i] = 1.0
        out[n] = t
    out["pitch"] = np.array([0.0, 1.0, 1.0, 0.0, 0.0]) / math.sqrt(2.0)
    out["roll"] = np.array([0.0, 1.0, -1.0, 0.0, 0.0]) / math.sqrt(2.0)
    return out


def spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def frequency_grid(dt: float, n: int = 1500) -> np.ndarray:
    """Log grid from 1e-3 rad/s to the Nyquist frequency ``pi / dt``."""
    return np.concatenate([np.logspace(-3, math.log10(0.999 * math.pi / dt), n - 1),
                           [math.pi / dt]])


def analyse(loop: Loop, w: np.ndarray | None = None, output_disk: bool = True) -> dict:
    """Every margin of the node (the JSON node of ``flightsw margins``)."""
    dt = loop.dt
    w = frequency_grid(dt) if w is None else w
    Lin = loop.loop_in()
    n_in = Lin.B.shape[1]
    # the loop's frequency response once, via the eigen-decomposition of A
    I_in = np.eye(n_in)

    def Sf(x: float) -> np.ndarray:
        return np.linalg.inv(I_in + Lin.freq(x))

    S_w = np.array([Sf(x) for x in w])

    A_cl = loop.closed(None, Lin)
    rho = spectral_radius(A_cl)
    res = {"alt_m": loop.alt_m, "mach": loop.mach, "weights": loop.weights,
           "closed_loop_spectral_radius": rho, "inputs": {}}
    res.update(loop.info)
    if rho >= 1.0:
        res["stable"] = False
        return res
    res["stable"] = True
    basis = loop_basis()
    dms = []
    for name in LOOPS:
        t = basis[name]
        # SISO loop with the others closed: 1 + L_t = 1 / (t' S t)
        def Lt(x: float, t=t) -> complex:
            return 1.0 / complex(t @ Sf(x) @ t) - 1.0

        def stable(k: float, t=t) -> bool:
            G = np.eye(n_in) + (k - 1.0) * np.outer(t, t)
            return spectral_radius(loop.closed(G, Lin)) < 1.0

        # an input the controller never moves (the flap at its trim) has L = 0
        if np.max(np.abs(Lin.C.T @ t)) == 0.0:
            m = LoopMargins(math.inf, math.inf, math.inf, math.nan, math.inf)
        else:
            m = siso_margins(Lt, w, stable,
                             1.0 / np.einsum("i,wij,j->w", t, S_w, t) - 1.0)
        res["inputs"][name] = m.to_dict()
        dms.append(m.delay_margin_s)
    a, wa, a_u = disk_margin(Sf, w, S_w=S_w)
    g, p = disk_to_gain_phase(a)
    res.update({"disk_margin_alpha": a, "disk_margin_db": _num(g), "disk_margin_deg": _num(p),
                "disk_margin_w_rad_s": wa, "disk_margin_alpha_unscaled": a_u,
                "delay_margin_ms": _num(min(dms) * 1000.0),
                "delay_ticks_all_inputs": delay_ticks(loop, Lin),
                "nav_delay_ticks": nav_delay_ticks(loop)})
    if output_disk:
        Lo = loop.loop_out()
        n_o = Lo.B.shape[1]
        I_o = np.eye(n_o)

        def So(x: float) -> np.ndarray:
            return np.linalg.inv(I_o + Lo.freq(x))

        ao, wo, ao_u = disk_margin(So, w)
        go, po = disk_to_gain_phase(ao)
        res.update({"output_disk_margin_db": _num(go), "output_disk_margin_deg": _num(po),
                    "output_disk_margin_alpha": ao, "output_disk_margin_alpha_unscaled": ao_u,
                    "outputs": [OUTPUTS[i] for i in loop.out_used()]})
    return res


def delay_ticks(loop: Loop, Lin: StateSpace | None = None, n_max: int = 20) -> int | None:
    """Smallest whole number of ticks of delay at every input that destabilises the loop."""
    L = loop.loop_in() if Lin is None else Lin
    n, m = L.A.shape[0], L.B.shape[1]
    for d in range(1, n_max + 1):
        # u_plant = u_ret delayed by d ticks: a shift register of d m states
        N = n + d * m
        A = np.zeros((N, N))
        A[:n, :n] = L.A
        A[:n, n + (d - 1) * m:] = L.B  # the oldest
        A[n:n + m, :n] = -L.C  # newest = u_ret = -C x
        for j in range(1, d):
            A[n + j * m:n + (j + 1) * m, n + (j - 1) * m:n + j * m] = np.eye(m)
        if spectral_radius(A) >= 1.0:
            return d
    return None


#: the plant outputs a late nav input delays (the INS and air-data state and the
#: engine's, as ``InProcessHal``'s ``nav_delay_s``); the surfaces' positions and
#: rates come from the servo feedback and stay current
NAV_DELAYED_OUTPUTS = tuple(range(12)) + (OUTPUTS.index("thrust_state"),)


def nav_delay_ticks(loop: Loop, n_max: int = 20,
                    delayed: tuple[int, ...] = NAV_DELAYED_OUTPUTS) -> int | None:
    """Smallest whole number of ticks of nav-input delay that destabilises the loop.

    The outputs ``delayed`` (indices into :data:`OUTPUTS`) reach the controller
    ``d`` ticks late, the others on time: a loop broken at the outputs but
    delayed on only part of them, which no single-loop margin describes. With
    every output delayed and a static controller it equals
    :func:`delay_ticks`; with the surfaces current it is what a late INS does
    to a controller that also reads its servos.
    """
    P, K = loop.plant, loop.ctrl
    sel = np.asarray(delayed, int)
    m = sel.size
    fresh = np.ones(P.C.shape[0], bool)
    fresh[sel] = False
    C_fresh = P.C * fresh[:, None]
    n_p, n_c = P.A.shape[0], K.A.shape[0]
    for d in range(1, n_max + 1):
        # state: plant, controller, then d samples of the delayed outputs (newest first)
        N = n_p + n_c + d * m
        Y = np.zeros((P.C.shape[0], N))  # what the controller reads, over the state
        Y[:, :n_p] = C_fresh
        Y[sel, n_p + n_c + (d - 1) * m + np.arange(m)] = 1.0  # the oldest sample
        U = K.D @ Y
        U[:, n_p:n_p + n_c] += K.C
        A = P.B @ U
        A[:, :n_p] += P.A
        Ak = K.B @ Y
        Ak[:, n_p:n_p + n_c] += K.A
        Z = np.zeros((d * m, N))
        Z[:m, :n_p] = P.C[sel]
        for j in range(1, d):
            Z[j * m:(j + 1) * m, n_p + n_c + (j - 1) * m:n_p + n_c + j * m] = np.eye(m)
        if spectral_radius(np.vstack([A, Ak, Z])) >= 1.0:
            return d
    return None


# =========================================================================== building


def _rk4_matrices(A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """RK4 on ``x' = A x + b`` with ``b`` held: ``x+ = Phi x + Gam b``."""
    n = A.shape[0]
    I = np.eye(n)
    hA = h * A
    Phi = I + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    Gam = h * (I + hA / 2 + hA @ hA / 6 + hA @ hA @ hA / 24)
    return Phi, Gam


def _servo_ss(wn: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]]), np.array([0.0, wn * wn]))


def plant_model(airframe, trim, dt: float, plant: str = "physical") -> tuple[StateSpace, dict]:
    """The plant at a trim: commands (5) -> :data:`OUTPUTS`, discrete at ``dt``.

    States: the 12-state, (position, rate) of the four surfaces, thrust (N).
    """
    from flightsw.control.lq import zoh
    from sim.linearize import linearize
    from sim.model import plant_of
    from src_common.atmosphere import isa

    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {PLANTS}, got {plant!r}")
    pl = plant_of(airframe)
    lin = linearize(pl, trim)
    A12 = np.asarray(lin.A, float)
    Bf = np.asarray(lin.B_forces, float)
    x0 = np.asarray(trim.x0, float)
    surf0 = np.asarray(trim.u0[:4], float)
    T0 = float(trim.thrust)
    # loads per rad of each surface (the flap: one-sided at its stop) and per N of thrust
    def loads(s: np.ndarray, T: float) -> np.ndarray:
        return np.asarray(pl.loads(x0, s, T)[0], float)

    h = 1e-4
    Bs = np.zeros((6, 4))
    for j in range(4):
        sp, sm = surf0.copy(), surf0.copy()
        sp[j] += h
        if j == 3 and surf0[3] - h < 0.0:  # flap at its 0 deg stop
            Bs[:, j] = (loads(sp, T0) - loads(surf0, T0)) / h
        else:
            sm[j] -= h
            Bs[:, j] = (loads(sp, T0) - loads(sm, T0)) / (2 * h)
    Bt = (loads(surf0, T0 + 1.0) - loads(surf0, T0 - 1.0)) / 2.0
    alt = float(trim.alt)
    tmax = float(pl.max_thrust(alt))
    dtmax_dh = (float(pl.max_thrust(alt + 1.0)) - float(pl.max_thrust(alt - 1.0))) / 2.0
    act = airframe.actuators
    wn, zeta = act.natural_frequency_rad_s, act.damping
    tau = airframe.engine.time_constant_s
    thr0 = T0 / tmax
    As, bs = _servo_ss(wn, zeta)
    n = 12 + 8 + 1
    iT = 20
    # continuous coupled model
    Ac = np.zeros((n, n))
    Bc = np.zeros((n, 5))
    Ac[:12, :12] = A12
    for j in range(4):
        ip = 12 + 2 * j
        Ac[:12, ip] = Bf @ Bs[:, j]
        Ac[ip:ip + 2, ip:ip + 2] = As
        Bc[ip:ip + 2, j] = bs
    Ac[:12, iT] = Bf @ Bt
    if tau > 0:
        Ac[iT, iT] = -1.0 / tau
        Ac[iT, 2] = -thr0 * dtmax_dh / tau  # T_cmd = thr Tmax(h), h = -Ze
        Bc[iT, 4] = tmax / tau
    if plant == "physical":
        Ad, Bd = zoh(Ac, Bc, dt)
    else:
        # the simulator's step: servos and engine first (exact, command held), their
        # end-of-step positions and thrust held over an RK4 step of the rigid body
        Ad = np.zeros((n, n))
        Bd = np.zeros((n, 5))
        As_d, bs_d = zoh(As, bs[:, None], dt)
        for j in range(4):
            ip = 12 + 2 * j
            Ad[ip:ip + 2, ip:ip + 2] = As_d
            Bd[ip:ip + 2, j] = bs_d[:, 0]
        a = math.exp(-dt / tau) if tau > 0 else 0.0
        Ad[iT, iT] = a
        Ad[iT, 2] = -(1.0 - a) * thr0 * dtmax_dh
        Bd[iT, 4] = (1.0 - a) * tmax
        Phi, Gam = _rk4_matrices(A12, dt)
        # the held inputs are the new (end-of-step) surface positions and thrust
        Bin = np.zeros((12, n))
        for j in range(4):
            Bin[:, 12 + 2 * j] = Bf @ Bs[:, j]
        Bin[:, iT] = Bf @ Bt
        Ad[:12, :12] = Phi
        Ad[:12] += Gam @ Bin @ Ad  # x+ = Phi x + Gam Bin s+, s+ = Ad_s s + Bd_s u
        Bd[:12] = Gam @ Bin @ Bd
    C = np.zeros((N_Y, n))
    C[:12, :12] = np.eye(12)
    for j in range(4):
        C[12 + j, 12 + 2 * j] = 1.0
    # engine state = thrust / Tmax(h)
    C[16, iT] = 1.0 / tmax
    C[16, 2] = T0 / tmax**2 * dtmax_dh  # d(1/Tmax) = -dTmax/Tmax^2, dh = -dZe
    for j in range(4):
        C[17 + j, 12 + 2 * j + 1] = 1.0
    _, _, rho, sound = isa(alt)
    return StateSpace(Ad, Bd, C, np.zeros((N_Y, 5)), dt), {
        "tmax_N": tmax, "dtmax_dh": dtmax_dh, "lin": lin, "B_surf": Bs, "B_thrust": Bt}


def controller_model(sched, node: tuple[int, int], airframe, dt: float,
                     actuator_feedback: str = "model") -> StateSpace:
    """The ``lq-alloc`` controller at schedule node ``(i, j)`` as a linear map.

    Inputs :data:`OUTPUTS` (deviations from the trim), outputs the five
    commands. States: the servo model (position, rate of rudder, eL, eR),
    the engine-lag estimate, the integrators, in a command-rate design the
    last command (the LQ's four inputs), and the weight set's pitch
    compensator (:mod:`flightsw.control.compensator`) if it has one.
    """
    from flightsw.control.lq import zoh

    if actuator_feedback not in ACTUATOR_FEEDBACK:
        raise ValueError(f"actuator_feedback must be one of {ACTUATOR_FEEDBACK}")
    st = list(sched.states)
    K = np.asarray(sched.K[node], float)
    lq = list(sched.inputs)
    act_of_lq = [INPUTS.index(n) for n in lq]
    has_act = "d_rud" in st
    has_cmd = "cmd_rudder" in st
    # controller states
    names = []
    if has_act:
        names += ["act_rud", "act_rud_rate", "act_el", "act_el_rate", "act_er", "act_er_rate"]
    names += ["thr_est"] + [f"z_{k}" for k in sched.integrators]
    if has_cmd:
        names += [f"c_{n}" for n in lq]
    if actuator_feedback == "measured" and has_act:
        names += ["pos_prev_rud", "pos_prev_el", "pos_prev_er"]
    comp = None
    if sched.meta.get("weights") is not None:
        from flightsw.control.weights import load_weights

        comp = load_weights(sched.meta["weights"]).pitch_compensator
    if comp is not None:
        from flightsw.control.compensator import discretise

        Af, bf, cf, df = discretise(comp, dt)
        names += [f"comp_{i}" for i in range(Af.shape[0])]
    nc = len(names)
    ix = {n: i for i, n in enumerate(names)}
    # e = Ey y + Ex xc
    ne = len(st)
    Ey = np.zeros((ne, N_Y))
    Ex = np.zeros((ne, nc))
    for i in range(12):
        Ey[i, i] = 1.0
    measured = actuator_feedback != "model"
    if measured:
        Ey[st.index("thr"), 16] = 1.0
    else:
        Ex[st.index("thr"), ix["thr_est"]] = 1.0
    if has_act:
        for j, (sn, cn) in enumerate(zip(("d_rud", "d_el", "d_er"), ("rud", "el", "er"),
                                         strict=True)):
            ip, ir = st.index(sn), st.index(sn + "_rate")
            if measured:
                Ey[ip, 12 + j] = 1.0
            else:
                Ex[ip, ix[f"act_{cn}"]] = 1.0
            if actuator_feedback == "measured":
                # the backward difference of the measured positions over the tick
                Ey[ir, 12 + j] = 1.0 / dt
                Ex[ir, ix[f"pos_prev_{cn}"]] = -1.0 / dt
            elif actuator_feedback == "measured-rate":
                Ey[ir, 17 + j] = 1.0
            else:
                Ex[ir, ix[f"act_{cn}_rate"]] = 1.0
    for k in sched.integrators:
        Ex[st.index(f"int_{k}"), ix[f"z_{k}"]] = 1.0
    if has_cmd:
        for n in lq:
            Ex[st.index(f"cmd_{n}"), ix[f"c_{n}"]] = 1.0
    # du (LQ order) = Gy y + Gx xc
    Gy = -K @ Ey
    Gx = -K @ Ex
    if has_cmd:
        Gy = dt * Gy
        Gx = dt * Gx
        for j, n in enumerate(lq):
            Gx[j, ix[f"c_{n}"]] += 1.0
    # the command sent: the LQ's through the pitch compensator (its symmetric elevon
    # part s = (du_eL + du_eR) / 2 filtered, du_e += F(s) - s); the command-rate
    # states stay the LQ's own (G*), the servo model and the outputs see the sent one
    Hy, Hx = Gy.copy(), Gx.copy()
    if comp is not None:
        jl, jr = lq.index("elevon_left"), lq.index("elevon_right")
        sy = 0.5 * (Gy[jl] + Gy[jr])
        sx = 0.5 * (Gx[jl] + Gx[jr])
        i0 = ix["comp_0"]
        for j in (jl, jr):
            Hy[j] += (df - 1.0) * sy
            Hx[j] += (df - 1.0) * sx
            Hx[j, i0:i0 + Af.shape[0]] += cf
    # commands (5): the LQ's inputs; the flap at its trim
    Cc = np.zeros((5, nc))
    Dc = np.zeros((5, N_Y))
    for j, a in enumerate(act_of_lq):
        Cc[a] = Hx[j]
        Dc[a] = Hy[j]
    # state update xc+ = Fx xc + Fy y (+ through du)
    Fx = np.zeros((nc, nc))
    Fy = np.zeros((nc, N_Y))
    if has_act:
        wn, zeta = airframe.actuators.natural_frequency_rad_s, airframe.actuators.damping
        As, bs = _servo_ss(wn, zeta)
        ph, g = zoh(As, bs[:, None], dt)
        for cn, name in zip(("rud", "el", "er"), _SERVO, strict=True):
            ip = ix[f"act_{cn}"]
            Fx[ip:ip + 2, ip:ip + 2] = ph
            jl = lq.index(name)
            Fx[ip:ip + 2] += np.outer(g[:, 0], Hx[jl])
            Fy[ip:ip + 2] += np.outer(g[:, 0], Hy[jl])
    tau = airframe.engine.time_constant_s
    a = math.exp(-dt / tau) if tau > 0 else 0.0
    it = ix["thr_est"]
    jt = lq.index("throttle")
    Fx[it, it] = a
    Fx[it] += (1.0 - a) * Hx[jt]
    Fy[it] += (1.0 - a) * Hy[jt]
    # integrators of the errors of this tick: alt -e[Ze], xtrack e[Ye]
    for k in sched.integrators:
        iz = ix[f"z_{k}"]
        Fx[iz, iz] += 1.0
        if k == "alt":
            Fy[iz, 2] += -dt
        else:
            Fy[iz, 1] += dt
    if has_cmd:
        for j, n in enumerate(lq):
            ic = ix[f"c_{n}"]
            Fx[ic] = Gx[j]
            Fy[ic] = Gy[j]
    if actuator_feedback == "measured" and has_act:
        for j, cn in enumerate(("rud", "el", "er")):
            Fy[ix[f"pos_prev_{cn}"], 12 + j] = 1.0
    if comp is not None:
        i0, nf = ix["comp_0"], Af.shape[0]
        Fx[i0:i0 + nf] = np.outer(bf, sx)
        Fx[i0:i0 + nf, i0:i0 + nf] += Af
        Fy[i0:i0 + nf] = np.outer(bf, sy)
    ss = StateSpace(Fx, Fy, Cc, Dc, dt)
    ss.names = names  # type: ignore[attr-defined]
    return ss


def node_loop(weights: str, alt_m: float, mach: float, dt: float = 0.01,
              plant: str = "physical", actuator_feedback: str = "model",
              airframe: str = "default", sched=None) -> Loop:
    """The loop at one flight condition: the design of the weight set there, and the plant."""
    from flightsw.control.design import build_schedule
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    af = load_airframe(airframe)
    if sched is None:
        sched = build_schedule(af, "lq-alloc", load_weights(weights), [alt_m], [mach], dt)
        node = (0, 0)
    else:
        node = (int(np.argmin(np.abs(sched.alts - alt_m))),
                int(np.argmin(np.abs(sched.machs - mach))))
    from flightsw.control.design import design_trim

    tr = design_trim(af, load_weights(weights), alt_m, mach)
    P, _ = plant_model(af, tr, dt, plant)
    C = controller_model(sched, node, af, dt, actuator_feedback)
    return Loop(P, C, alt_m, mach, weights, {"plant": plant,
                                             "actuator_feedback": actuator_feedback})


# =========================================================================== checks


def _air_data(x: np.ndarray) -> tuple[float, float, float]:
    """alpha, beta, airspeed of a 12-state in still air."""
    u, v, w = float(x[3]), float(x[4]), float(x[5])
    vt = math.sqrt(u * u + v * v + w * w)
    return math.atan2(w, u), math.asin(v / vt), vt


def check_controller(weights: str, alt_m: float = 5000.0, mach: float = 0.45,
                     n_ticks: int = 400, scale: float = 1e-4, seed: int = 0,
                     dt: float = 0.01, actuator_feedback: str = "model", sched=None) -> dict:
    """The linear controller against :class:`LqAllocController` + its allocator.

    Both are fed the same small random nav sequence about the trim (a random
    walk of every state, the surfaces and thrust near their trims); returns
    the largest command difference and the largest command deviation (rad or
    throttle), and their ratio. ``sched``: a one-node schedule of the weight
    set at the condition (built if None).
    """
    from flightsw.control.design import build_schedule
    from flightsw.control.lq_alloc import LqAllocController
    from flightsw.control.weights import load_weights
    from src_common.atmosphere import isa
    from src_common.config import load_airframe

    af = load_airframe("default")
    w = load_weights(weights)
    if sched is None:
        sched = build_schedule(af, "lq-alloc", w, [alt_m], [mach], dt)
    C = controller_model(sched, (0, 0), af, dt, actuator_feedback)
    ctrl = LqAllocController.for_airframe(sched, af)
    _set_feedback(ctrl, actuator_feedback)
    u0 = np.asarray(sched.u_trim[0, 0], float)
    x0 = np.asarray(sched.x_trim[0, 0], float)
    ctrl.reset(u0)
    rng = np.random.default_rng(seed)
    xc = np.zeros(C.A.shape[0])
    y = np.zeros(N_Y)
    d_max = e_max = 0.0
    for _ in range(n_ticks):
        y += scale * rng.standard_normal(N_Y)
        y[12 + 3] = 0.0  # the flap stays where it is
        x = x0 + y[:12]
        a, b, vt = _air_data(x)
        h = -float(x[2])
        nav_act = u0.copy()
        nav_act[:4] += y[12:16]
        thrust = (u0[4] + y[16]) * _tmax(af, h)
        if actuator_feedback == "measured":
            ctrl.measure(nav_act, thrust)
        ctrl.step(x, h, vt / isa(h)[3], x0, 0.0, dt, a, b, vt)
        u_lin = C.C @ xc + C.D @ y
        xc = C.A @ xc + C.B @ y
        du = ctrl.u_cmd - u0
        d_max = max(d_max, float(np.max(np.abs(du - u_lin))))
        e_max = max(e_max, float(np.max(np.abs(du))))
    return {"ticks": n_ticks, "max_command_error": d_max, "max_command": e_max,
            "relative_error": d_max / e_max if e_max > 0 else math.inf}


def _tmax(af, alt: float) -> float:
    from src_common.atmosphere import isa
    from src_common.engine import engine_params, max_thrust

    return float(max_thrust(isa(alt)[2], engine_params(af.engine)))


def _set_feedback(ctrl, actuator_feedback: str) -> None:
    if actuator_feedback == "measured":
        ctrl.actuator_feedback = "measured"


def check_loop(weights: str, alt_m: float = 5000.0, mach: float = 0.45,
               n_ticks: int = 300, dx: dict | None = None, dt: float = 0.01,
               actuator_feedback: str = "model", plant: str = SIM_PLANT, sched=None) -> dict:
    """The linear loop (``plant``, the simulator's) against the simulator flown by the controller.

    Two closed-loop flights of :class:`sim.model.Simulator` with
    :class:`LqAllocController` from the design trim along the trim path, one
    with the initial perturbation ``dx`` (state name -> value; default a
    vertical-velocity and roll-rate kick); their difference against the
    linear loop's response. Returns the largest state difference, the
    largest perturbation response and their ratio.
    """
    from flightsw.control.design import build_schedule, design_trim
    from flightsw.control.lq_alloc import LqAllocController
    from flightsw.control.weights import load_weights
    from sim.eom import dcm_from_euler
    from sim.model import Simulator
    from src_common.config import load_airframe
    from src_common.state import (
        NAV_ACT,
        NAV_ALPHA,
        NAV_ALT,
        NAV_BETA,
        NAV_MACH,
        NAV_THRUST,
        NAV_VT,
        NAV_X,
    )

    af = load_airframe("default")
    w = load_weights(weights)
    if sched is None:
        sched = build_schedule(af, "lq-alloc", w, [alt_m], [mach], dt)
    tr = design_trim(af, w, alt_m, mach)
    loop = Loop(plant_model(af, tr, dt, plant)[0],
                controller_model(sched, (0, 0), af, dt, actuator_feedback), alt_m, mach, weights)
    x0 = np.asarray(tr.x0, float)
    Cm = np.zeros((3, 3))
    dcm_from_euler(x0[6], x0[7], x0[8], Cm)
    v_ned = Cm @ x0[3:6]
    dx = {"W": 0.02, "P": 2e-4} if dx is None else dx
    from src_common.state import STATE_NAMES

    d0 = np.zeros(12)
    for k, v in dx.items():
        d0[STATE_NAMES.index(k)] = v
    runs = []
    for pert in (np.zeros(12), d0):
        sim = Simulator(af, dt=dt, actuator_mode="realistic")
        sim.reset(x0=x0 + pert, u0=np.asarray(tr.u0, float), thrust0=float(tr.thrust))
        ctrl = LqAllocController.for_airframe(sched, af)
        _set_feedback(ctrl, actuator_feedback)
        ctrl.reset(np.asarray(tr.u0, float))
        xs = np.zeros((n_ticks + 1, 12))
        nav = sim.nav
        for k in range(n_ticks + 1):
            xs[k] = nav[NAV_X]
            if k == n_ticks:
                break
            ref = x0.copy()
            ref[:3] += v_ned * (k * dt)
            if actuator_feedback == "measured":
                ctrl.measure(nav[NAV_ACT], nav[NAV_THRUST])
            u = ctrl.step(nav[NAV_X], nav[NAV_ALT], nav[NAV_MACH], ref, 0.0, dt,
                          nav[NAV_ALPHA], nav[NAV_BETA], nav[NAV_VT])
            nav = sim.step(u)
        runs.append(xs)
    d_sim = runs[1] - runs[0]
    Acl = loop.closed()
    z = np.zeros(Acl.shape[0])
    z[:12] = d0
    d_lin = np.zeros_like(d_sim)
    for k in range(n_ticks + 1):
        d_lin[k] = z[:12]
        z = Acl @ z
    # each state against its own largest response (those that respond at all)
    scale = np.max(np.abs(d_sim), axis=0)
    err = np.max(np.abs(d_sim - d_lin), axis=0)
    keep = scale > 1e-9
    rel = err[keep] / scale[keep]
    return {"ticks": n_ticks, "perturbation": dx, "max_relative_error": float(np.max(rel)),
            "relative_error": {STATE_NAMES[i]: float(r)
                               for i, r in zip(np.nonzero(keep)[0], rel, strict=True)},
            "response": {STATE_NAMES[i]: float(scale[i]) for i in np.nonzero(keep)[0]}}


# =========================================================================== nonlinear check


def input_gain(loop_name: str, gain: float) -> np.ndarray:
    """The 5 x 5 gain at the actuator inputs that scales one loop (:data:`LOOPS`) by ``gain``."""
    if loop_name not in LOOPS:
        raise ValueError(f"loop must be one of {LOOPS}, got {loop_name!r}")
    t = loop_basis()[loop_name]
    return np.eye(5) + (float(gain) - 1.0) * np.outer(t, t)


class PerturbedInputs:
    """Gain ``G`` and ``delay_ticks`` of delay at the actuator inputs, about ``u_ref``.

    ``apply(u)`` returns what the actuators get this tick:
    ``u_ref + G (u_{k-d} - u_ref)`` (the perturbation acts on the command's
    deviation from the operating point, as in the linear loop).
    """

    def __init__(self, G: np.ndarray, delay_ticks: int, u_ref: np.ndarray | None = None):
        if delay_ticks < 0:
            raise ValueError(f"delay_ticks must be >= 0, got {delay_ticks}")
        self.G = np.asarray(G, float)
        self.d = int(delay_ticks)
        self.u_ref = None if u_ref is None else np.asarray(u_ref, float).copy()
        self._buf: list[np.ndarray] | None = None
        self._out = np.zeros(5)

    def apply(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, float)
        if self.u_ref is None:
            self.u_ref = u.copy()
        if self._buf is None:  # before the first command: the first one held
            self._buf = [u.copy() for _ in range(self.d)]
        self._buf.append(u.copy())
        old = self._buf.pop(0)
        np.dot(self.G, old - self.u_ref, out=self._out)
        self._out += self.u_ref
        return self._out


def perturbed_hal(G: np.ndarray, delay_ticks: int = 0) -> Callable:
    """A ``hal_wrap`` for :func:`flightsw.scenario.fly`: the HAL with ``G`` and a delay
    inserted at the actuator inputs (about the simulator's actuators at the first command:
    the trim the flight starts from)."""

    class _Hal:
        def __init__(self, inner):
            self._inner = inner
            self._p = PerturbedInputs(G, delay_ticks)

        def write_actuators(self, u5: np.ndarray) -> None:
            if self._p.u_ref is None:
                sim = self._inner.sim
                self._p.u_ref = np.concatenate([sim.surfaces, [sim.throttle]])
            self._inner.write_actuators(self._p.apply(u5))

        def __getattr__(self, name: str):
            return getattr(self._inner, name)

    return _Hal


def sim_check(weights: str, loop_name: str = "pitch", gain: float = 1.0, delay_ticks: int = 0,
              alt_m: float = 5000.0, mach: float = 0.45, duration_s: float = 6.0,
              kick: dict | None = None, dt: float = 0.01,
              actuator_feedback: str = "model", sched=None, nav_delay_ticks: int = 0) -> dict:
    """Fly the nonlinear simulator with a gain or delay at the actuator inputs.

    The controller (:class:`LqAllocController`) flies the design trim's path
    from a small kick (default a pitch-rate of 0.01 rad/s), with ``gain`` on
    loop ``loop_name`` and ``delay_ticks`` at every input
    (:class:`PerturbedInputs`), and ``nav_delay_ticks`` of delay on the nav
    input's state, air data and thrust (:data:`NAV_DELAYED_OUTPUTS`; the
    surfaces' feedback current, as ``InProcessHal``'s ``nav_delay_s``).
    Returns the pitch and roll rate deviation's peak over the first and the
    last second, their ratio ``growth`` (> 1: the oscillation grows), the
    last second's peak over the one before (``growth_last_s``: near 1 for an
    oscillation of constant amplitude, a limit cycle) and whether the flight
    diverged.
    """
    from flightsw.control.design import build_schedule, design_trim
    from flightsw.control.lq_alloc import LqAllocController
    from flightsw.control.weights import load_weights
    from sim.eom import dcm_from_euler
    from sim.model import Simulator
    from src_common.config import load_airframe
    from src_common.state import (
        NAV_ACT,
        NAV_ALPHA,
        NAV_ALT,
        NAV_BETA,
        NAV_MACH,
        NAV_THRUST,
        NAV_VT,
        NAV_X,
        STATE_NAMES,
    )

    if actuator_feedback not in ("model", "measured"):
        raise ValueError(f"the controller flies 'model' or 'measured' actuator feedback, not "
                         f"{actuator_feedback!r} (analysis only)")
    af = load_airframe("default")
    w = load_weights(weights)
    if sched is None:
        sched = build_schedule(af, "lq-alloc", w, [alt_m], [mach], dt)
    tr = design_trim(af, w, alt_m, mach)
    x0 = np.asarray(tr.x0, float)
    Cm = np.zeros((3, 3))
    dcm_from_euler(x0[6], x0[7], x0[8], Cm)
    v_ned = Cm @ x0[3:6]
    kick = {"Q": 0.01} if kick is None else kick
    d0 = np.zeros(12)
    for k, v in kick.items():
        d0[STATE_NAMES.index(k)] = v
    n = int(round(duration_s / dt))
    u0 = np.asarray(tr.u0, float)
    pert = PerturbedInputs(input_gain(loop_name, gain), delay_ticks, u0)
    sim = Simulator(af, dt=dt, actuator_mode="realistic")
    sim.reset(x0=x0 + d0, u0=u0, thrust0=float(tr.thrust))
    ctrl = LqAllocController.for_airframe(sched, af)
    _set_feedback(ctrl, actuator_feedback)
    ctrl.reset(u0)
    if nav_delay_ticks < 0:
        raise ValueError(f"nav_delay_ticks must be >= 0, got {nav_delay_ticks}")
    nav = sim.nav
    n_late = NAV_ACT.start  # time stamp, state, air data, thrust
    ring = np.tile(nav, (nav_delay_ticks + 1, 1))
    late = nav.copy()
    rates = np.zeros((n, 2))
    diverged = False
    for k in range(n):
        rates[k] = nav[NAV_X][[10, 9]] - x0[[10, 9]]
        ref = x0.copy()
        ref[:3] += v_ned * (k * dt)
        if nav_delay_ticks:
            ring[k % ring.shape[0]] = nav
            np.copyto(late, nav)
            late[:n_late] = ring[(k + 1) % ring.shape[0], :n_late]
            seen = late
        else:
            seen = nav
        if actuator_feedback != "model":
            ctrl.measure(seen[NAV_ACT], seen[NAV_THRUST])
        u = ctrl.step(seen[NAV_X], seen[NAV_ALT], seen[NAV_MACH], ref, 0.0, dt,
                      seen[NAV_ALPHA], seen[NAV_BETA], seen[NAV_VT])
        nav = sim.step(pert.apply(u))
        if not np.all(np.isfinite(nav)) or abs(nav[NAV_X][10]) > 2.0 or nav[NAV_ALT] < 0:
            diverged = True
            rates = rates[:k + 1]
            break
    m = int(round(1.0 / dt))
    first = float(np.max(np.abs(rates[:m])))
    last = float(np.max(np.abs(rates[-m:])))
    prev = float(np.max(np.abs(rates[-2 * m:-m]))) if len(rates) >= 2 * m else first
    return {"weights": weights, "loop": loop_name, "gain": gain, "delay_ticks": delay_ticks,
            "nav_delay_ticks": nav_delay_ticks,
            "alt_m": alt_m, "mach": mach, "duration_s": len(rates) * dt,
            "peak_rate_first_s": first, "peak_rate_last_s": last,
            "growth": last / first if first > 0 else math.inf,
            "growth_last_s": last / prev if prev > 0 else math.inf, "diverged": diverged}
