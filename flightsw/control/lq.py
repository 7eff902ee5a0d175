"""Linear-quadratic design on the linearised SRC (thesis 5.1, 5.3, 7.1).

Two design models are built from one linearisation (``sim.linearize``):

``force``
    The thesis' design (5.2.1): the inputs are the six body forces and
    moments (``B_forces``, 12x6), Bryson weights of 5.1.2/5.1.3.
``actuator``
    Ours: the inputs are the actuators themselves (rudder, left and right
    elevon in rad, throttle), ``B_u = B_forces @ B_act`` (12x4) through the
    control-effectiveness matrix (5.13). The engine's first-order lag is a
    design state (the throttle commands a thrust that arrives with time
    constant tau), so the controller knows thrust is slow.

Both can be augmented with integral states (7.1): the integral of the
altitude error, and optionally of the cross-track error.

Integral-state order (when present) is fixed: ``[alt, xtrack]``.

The actuator model can also carry the turbulence as a disturbance model
(``gust``): three first-order Markov states ``[gust_u, gust_v, gust_w]``
(body-axis air-mass velocity, time constants ``L / V`` of the Dryden scale
lengths), entering the airframe through ``E = d xdot / d gust`` (the
aerodynamic loads see the air-relative velocity, the kinematics the inertial
one). They are uncontrollable and stable and carry no weight, so the Riccati
solution is that of the airframe alone; their gain columns are the optimal
feed-forward of the measured gust (LQ with a known disturbance model,
full information: the gust is what the inertial and the air-data velocities
disagree on). Gust states, when present, come after the integrators.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsw.control.schedule import B_ACT_INPUTS

DEG = np.pi / 180.0

# design-state indices in the 12-state thesis order
XN, YE, ZE, U, V, W, PHI, THETA, PSI, P, Q, R = range(12)
# No speed integrator: the along-track position error already integrates the speed
# error, and a second integrator of the same signal is an uncontrollable mode.
INTEGRATOR_NAMES = ("alt", "xtrack")
GUST_NAMES = ("gust_u", "gust_v", "gust_w")


def bryson(max_values) -> np.ndarray:
    """Bryson's inverse-square rule (5.6, 5.7): ``diag(1 / max**2)``."""
    m = np.asarray(max_values, dtype=float)
    if np.any(m <= 0):
        raise ValueError("Bryson maxima must be positive")
    return np.diag(1.0 / m**2)  # an infinite maximum is an unweighted state


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
        dt: float | None = None, R_rate: np.ndarray | None = None) -> np.ndarray:
    """LQ gain ``K`` (u = -K x).

    With ``dt`` None: the continuous-time design of the thesis (algebraic
    Riccati equation). With a control period ``dt``: the sampled-data design
    the flight software actually runs, on the zero-order-hold discretisation
    of ``(A, B)`` with ``Q dt``, ``R dt``. The distinction matters here: the
    thesis' weights put a roll-rate pole near -790 rad/s, which no 100 Hz
    loop can realise (|lambda dt| >> 2); the discrete design keeps the slow
    modes of the continuous one and makes the fast ones realisable.

    With ``R_rate`` (needs ``dt``): the command-rate design of
    :func:`rate_augmented`; ``K`` (m x (n + m)) multiplies ``[x; u_prev]`` and
    gives the command rate ``v`` (``u = u_prev + v dt``).
    """
    import control  # python-control; imported lazily so flight code loads fast

    if dt is None:
        if R_rate is not None:
            raise ValueError("a command-rate design is a sampled-data design: give dt")
        K, _, _ = control.lqr(A, B, Q, R)
        return np.asarray(K)
    if R_rate is not None:
        Aa, Ba = rate_augmented(A, B, dt)
        n, m = B.shape
        Qa = np.zeros((n + m, n + m))
        Qa[:n, :n] = Q
        Qa[n:, n:] = R
        K, _, _ = control.dlqr(Aa, Ba, Qa * dt, R_rate * dt)
        return np.asarray(K)
    Ad, Bd = zoh(A, B, dt)
    K, _, _ = control.dlqr(Ad, Bd, Q * dt, R * dt)
    return np.asarray(K)


def rate_augmented(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Sampled-data model with the held command as a state and its rate as the input.

    ``z = [x; u_prev]``, input ``v``: the command of this tick is
    ``u = u_prev + v dt`` (applied now, no delay), so::

        x_{k+1} = Ad x_k + Bd (u_prev + v dt),    u_prev_{k+1} = u_prev + v dt.

    Weighting ``v`` is a frequency-shaped LQ: it penalises the command rate the
    servo and the allocator's rate limit see, and the command itself becomes a
    state (weighted by the old input weight). The controller feeds back the
    command actually sent, so it knows when the allocator limited it.
    """
    Ad, Bd = zoh(A, B, dt)
    n, m = B.shape
    Aa = np.zeros((n + m, n + m))
    Aa[:n, :n] = Ad
    Aa[:n, n:] = Bd
    Aa[n:, n:] = np.eye(m)
    Ba = np.vstack([Bd * dt, np.eye(m) * dt])
    return Aa, Ba


def discrete_closed_loop(model, K: np.ndarray, dt: float) -> np.ndarray:
    """The sampled-data closed-loop matrix of ``model`` under ``K``.

    ``K`` with ``n`` columns: ``Ad - Bd K``; with ``n + m`` (a command-rate
    design): ``Aa - Ba K`` of :func:`rate_augmented`.
    """
    n, m = model.B.shape
    if K.shape[1] == n:
        Ad, Bd = zoh(model.A, model.B, dt)
    elif K.shape[1] == n + m:
        Ad, Bd = rate_augmented(model.A, model.B, dt)
    else:
        raise ValueError(f"gain with {K.shape[1]} columns for a {n}-state, {m}-input model")
    return Ad - Bd @ K


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (exact, via the augmented matrix exponential)."""
    from scipy.linalg import expm

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * dt)
    return E[:n, :n], E[:n, n:]


@dataclass
class DesignModel:
    """``xdot = A x + B u`` with named states and inputs."""

    A: np.ndarray
    B: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]


def integrator_rows(integrators: tuple[str, ...], n: int) -> np.ndarray:
    """Rows C of ``z_dot = C x`` for the requested integral states.

    ``alt`` integrates the altitude error (-Ze), ``xtrack`` the cross-track
    error (Ye in the path frame).
    """
    rows = []
    for name in integrators:
        c = np.zeros(n)
        if name == "alt":
            c[ZE] = -1.0
        elif name == "xtrack":
            c[YE] = 1.0
        else:
            raise ValueError(f"unknown integrator {name!r}; choose from {INTEGRATOR_NAMES}")
        rows.append(c)
    return np.array(rows).reshape(len(integrators), n)


def augment_integral(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Augment ``(A, B)`` with ``z_dot = C x`` (7.5): integral states appended last."""
    n, m = B.shape
    k = C.shape[0]
    Aa = np.zeros((n + k, n + k))
    Aa[:n, :n] = A
    Aa[n:, :n] = C
    Ba = np.zeros((n + k, m))
    Ba[:n] = B
    return Aa, Ba


def force_design_model(lin, integrators: tuple[str, ...] = ()) -> DesignModel:
    """Thesis design model: inputs are body forces and moments (12x6)."""
    A = np.asarray(lin.A, float)
    B = np.asarray(lin.B_forces, float)
    states = tuple(STATE12)
    if integrators:
        A, B = augment_integral(A, B, integrator_rows(integrators, 12))
        states = states + tuple(f"int_{n}" for n in integrators)
    return DesignModel(A, B, states, ("X", "Y", "Z", "L", "M", "N"))


def actuator_effectiveness(lin) -> np.ndarray:
    """(5.13) in SI: 6x4, columns :data:`B_ACT_INPUTS` (surfaces per rad, throttle per unit)."""
    Bact = np.array(lin.B_actuators, float).copy()
    Bact[:, :3] /= DEG  # linearisation reports per degree
    return Bact


def augment_disturbance(A: np.ndarray, B: np.ndarray, E: np.ndarray,
                        tau_s) -> tuple[np.ndarray, np.ndarray]:
    """Append disturbance states ``d_dot = -d / tau`` acting through ``E`` on the first rows.

    ``E`` is (r x k) with ``r <= n``: the disturbance enters ``xdot[:r]``.
    """
    n, m = B.shape
    r, k = E.shape
    Aa = np.zeros((n + k, n + k))
    Aa[:n, :n] = A
    Aa[:r, n:] = E
    Aa[n:, n:] = np.diag(-1.0 / np.asarray(tau_s, float))
    Ba = np.zeros((n + k, m))
    Ba[:n] = B
    return Aa, Ba


def actuator_design_model(lin, engine_tau_s: float, integrators: tuple[str, ...] = (),
                          act_wn: float | None = None, act_zeta: float = 0.7,
                          gust_E: np.ndarray | None = None,
                          gust_tau_s=None) -> DesignModel:
    """Our design model: actuator inputs, with the engine lag as a state.

    States: the 12 of the thesis, then ``thr`` (achieved throttle, the lagged
    throttle command), then (with ``act_wn``) position and rate of the
    second-order rudder, left and right elevon actuators, then the integral
    states. Inputs: rudder, elevon L, elevon R commands (rad), throttle
    command. Without the actuator states a 40 rad/s servo in the loop of a
    15 rad/s unstable short period is enough to destabilise the design.
    """
    A12 = np.asarray(lin.A, float)
    Bf = np.asarray(lin.B_forces, float)
    Bact = actuator_effectiveness(lin)
    Bu = Bf @ Bact  # 12x4
    n = 13
    A = np.zeros((n, n))
    A[:12, :12] = A12
    B = np.zeros((n, 4))
    B[:12, :3] = Bu[:, :3]
    if engine_tau_s > 0:
        A[:12, 12] = Bu[:, 3]
        A[12, 12] = -1.0 / engine_tau_s
        B[12, 3] = 1.0 / engine_tau_s
    else:  # instant engine: the throttle acts directly, thr state decoupled
        B[:12, 3] = Bu[:, 3]
        A[12, 12] = -1.0
        B[12, 3] = 1.0
    states = tuple(STATE12) + ("thr",)
    if act_wn is not None:
        # surfaces act through their positions; the command drives a second-order servo
        na = n + 6
        A2 = np.zeros((na, na))
        A2[:n, :n] = A
        B2 = np.zeros((na, 4))
        B2[:n, 3] = B[:n, 3]
        for j in range(3):
            ip, iv = n + 2 * j, n + 2 * j + 1
            A2[:12, ip] = Bu[:, j]
            A2[ip, iv] = 1.0
            A2[iv, ip] = -act_wn**2
            A2[iv, iv] = -2.0 * act_zeta * act_wn
            B2[iv, j] = act_wn**2
        A, B, n = A2, B2, na
        states = states + ("d_rud", "d_rud_rate", "d_el", "d_el_rate", "d_er", "d_er_rate")
    if integrators:
        C = np.zeros((len(integrators), n))
        C[:, :12] = integrator_rows(integrators, 12)
        A, B = augment_integral(A, B, C)
        states = states + tuple(f"int_{k}" for k in integrators)
    if gust_E is not None:
        A, B = augment_disturbance(A, B, np.asarray(gust_E, float), gust_tau_s)
        states = states + GUST_NAMES
    return DesignModel(A, B, states, B_ACT_INPUTS)


STATE12 = ("Xn", "Ye", "Ze", "U", "V", "W", "phi", "theta", "psi", "P", "Q", "R")


def closed_loop_eigenvalues(model: DesignModel, K: np.ndarray) -> np.ndarray:
    return np.linalg.eigvals(model.A - model.B @ K)


def pinv_closed_loop(model: DesignModel, K: np.ndarray, B_act: np.ndarray, dt: float,
                     servo: tuple[float, float] | None = None) -> np.ndarray:
    """Sampled-data closed loop of the thesis' force LQ allocated by ``pinv(B_act)``.

    The force design ``tau = -K x`` (12 or more design states, 6 forces) is
    turned into four actuator commands ``u = pinv(B_act) tau`` (5.9), which
    produce the forces ``B_act u``: on the airframe the loop is
    ``A - B_f (B_act pinv(B_act)) K``, the design's ``A - B_f K`` seen through
    the projection onto the four-dimensional range of ``B_act``. With
    ``servo = (wn, zeta)`` the three surfaces follow their commands through
    second-order servos (the throttle stays instant: the engine lag is slow
    against everything here). Returns the discrete closed-loop matrix (zero-order
    hold at ``dt``), whose eigenvalues ``z`` give continuous rates ``log(z) / dt``.
    """
    A, Bf = model.A, model.B
    n = A.shape[0]
    Bp = np.linalg.pinv(B_act)
    if servo is None:
        Ad, Bd = zoh(A, Bf @ B_act, dt)
        return Ad - Bd @ (Bp @ K)
    wn, zeta = servo
    N = n + 6  # plus servo position and rate of rudder, eL, eR
    Ac = np.zeros((N, N))
    Bc = np.zeros((N, 4))
    Ac[:n, :n] = A
    Ac[:n, n:n + 3] = Bf @ B_act[:, :3]
    Bc[:n, 3] = Bf @ B_act[:, 3]
    for j in range(3):
        Ac[n + j, n + 3 + j] = 1.0
        Ac[n + 3 + j, n + j] = -wn * wn
        Ac[n + 3 + j, n + 3 + j] = -2.0 * zeta * wn
        Bc[n + 3 + j, j] = wn * wn
    Ad, Bd = zoh(Ac, Bc, dt)
    Kx = np.zeros((4, N))
    Kx[:, :n] = Bp @ K
    return Ad - Bd @ Kx
