"""Rigid-body equations of motion over a flat, non-rotating Earth (NED).

Two attitude forms share the same translational and rotational dynamics:

- Euler angles, state in the thesis order (5.4)
  ``x = [Xn, Ye, Ze, U, V, W, phi, theta, psi, P, Q, R]``, kinematics (4.2)-(4.7);
  singular at theta = +-90 deg.
- Quaternion, ``xq = [Xn, Ye, Ze, U, V, W, q0, q1, q2, q3, P, Q, R]`` (13 states,
  scalar first, rotating body axes into NED), free of that singularity.

Dynamics, with the total body-axis force ``F`` and moment ``M`` about the c.g.
(gravity included in ``F`` by the caller)::

    Vb_dot    = F / m - omega x Vb
    omega_dot = J^-1 (M - omega x (J omega))       (full tensor, products included)
    Xe_dot    = C_bn Vb                            (C_bn: body to NED)

Every kernel writes into a caller-supplied output array and allocates nothing,
so the per-step path stays allocation free under numba.
"""

from __future__ import annotations

import math

import numpy as np

from src_common.jit import njit

N_QSTATE = 13
# indices into the quaternion state
QX = slice(0, 3)
QV = slice(3, 6)
Q0, Q1, Q2, Q3 = 6, 7, 8, 9
QP, QQ, QR = 10, 11, 12


# --------------------------------------------------------------------------- rotations


@njit
def dcm_from_euler(phi, theta, psi, C):
    """Body-to-NED direction cosine matrix for 3-2-1 Euler angles, into ``C`` (3x3)."""
    cph = math.cos(phi)
    sph = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cps = math.cos(psi)
    sps = math.sin(psi)
    C[0, 0] = cth * cps
    C[0, 1] = sph * sth * cps - cph * sps
    C[0, 2] = cph * sth * cps + sph * sps
    C[1, 0] = cth * sps
    C[1, 1] = sph * sth * sps + cph * cps
    C[1, 2] = cph * sth * sps - sph * cps
    C[2, 0] = -sth
    C[2, 1] = sph * cth
    C[2, 2] = cph * cth


@njit
def dcm_from_quat(q0, q1, q2, q3, C):
    """Body-to-NED direction cosine matrix of a unit quaternion (scalar first), into ``C``."""
    C[0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    C[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    C[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    C[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    C[1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    C[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    C[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    C[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    C[2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


@njit
def euler_to_quat(phi, theta, psi, q):
    """Unit quaternion (scalar first) of 3-2-1 Euler angles, into ``q`` (4,)."""
    c1 = math.cos(0.5 * phi)
    s1 = math.sin(0.5 * phi)
    c2 = math.cos(0.5 * theta)
    s2 = math.sin(0.5 * theta)
    c3 = math.cos(0.5 * psi)
    s3 = math.sin(0.5 * psi)
    q[0] = c1 * c2 * c3 + s1 * s2 * s3
    q[1] = s1 * c2 * c3 - c1 * s2 * s3
    q[2] = c1 * s2 * c3 + s1 * c2 * s3
    q[3] = c1 * c2 * s3 - s1 * s2 * c3


@njit
def quat_to_euler(q0, q1, q2, q3, e):
    """3-2-1 Euler angles (phi, theta, psi) of a quaternion, into ``e`` (3,).

    At theta = +-90 deg phi and psi are not separable; the split returned there
    is whatever atan2 gives, the rotation itself is exact.
    """
    n = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    s = 2.0 * (q0 * q2 - q1 * q3) / n
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    e[0] = math.atan2(2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
    e[1] = math.asin(s)
    e[2] = math.atan2(2.0 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)


@njit
def state_euler_to_quat(x, xq):
    """Thesis-order 12-state to the 13-state quaternion form."""
    for i in range(6):
        xq[i] = x[i]
    euler_to_quat(x[6], x[7], x[8], xq[6:10])
    xq[10] = x[9]
    xq[11] = x[10]
    xq[12] = x[11]


@njit
def state_quat_to_euler(xq, x):
    """13-state quaternion form to the thesis-order 12-state."""
    for i in range(6):
        x[i] = xq[i]
    quat_to_euler(xq[6], xq[7], xq[8], xq[9], x[6:9])
    x[9] = xq[10]
    x[10] = xq[11]
    x[11] = xq[12]


@njit
def normalize_quat(xq):
    """Renormalise the attitude quaternion of a 13-state in place (integration drift)."""
    n = math.sqrt(xq[6] * xq[6] + xq[7] * xq[7] + xq[8] * xq[8] + xq[9] * xq[9])
    for i in range(6, 10):
        xq[i] /= n


# --------------------------------------------------------------------------- dynamics


@njit
def _body_dynamics(u, v, w, p, q, r, F, M, mass, J, Jinv, out, ov, ow):
    """Translational accelerations into ``out[ov:ov+3]``, angular ones into ``out[ow:ow+3]``."""
    inv_m = 1.0 / mass
    out[ov] = F[0] * inv_m - (q * w - r * v)
    out[ov + 1] = F[1] * inv_m - (r * u - p * w)
    out[ov + 2] = F[2] * inv_m - (p * v - q * u)
    # h = J omega; omega_dot = J^-1 (M - omega x h)
    hx = J[0, 0] * p + J[0, 1] * q + J[0, 2] * r
    hy = J[1, 0] * p + J[1, 1] * q + J[1, 2] * r
    hz = J[2, 0] * p + J[2, 1] * q + J[2, 2] * r
    tx = M[0] - (q * hz - r * hy)
    ty = M[1] - (r * hx - p * hz)
    tz = M[2] - (p * hy - q * hx)
    out[ow] = Jinv[0, 0] * tx + Jinv[0, 1] * ty + Jinv[0, 2] * tz
    out[ow + 1] = Jinv[1, 0] * tx + Jinv[1, 1] * ty + Jinv[1, 2] * tz
    out[ow + 2] = Jinv[2, 0] * tx + Jinv[2, 1] * ty + Jinv[2, 2] * tz


@njit
def rhs_euler(x, F, M, mass, J, Jinv, xdot):
    """Right-hand side of the Euler-angle 6-DoF equations, thesis (4.2)-(4.7).

    Parameters
    ----------
    x : (12,) state, thesis order.
    F, M : (3,) total body-axis force (N, gravity included) and moment about the c.g. (N m).
    mass : kg. J, Jinv : (3, 3) inertia tensor about the c.g. and its inverse.
    xdot : (12,) output.
    """
    u = x[3]
    v = x[4]
    w = x[5]
    phi = x[6]
    theta = x[7]
    psi = x[8]
    p = x[9]
    q = x[10]
    r = x[11]
    cph = math.cos(phi)
    sph = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cps = math.cos(psi)
    sps = math.sin(psi)
    # (4.2)-(4.4): C_bn Vb
    xdot[0] = (cth * cps * u + (sph * sth * cps - cph * sps) * v
               + (cph * sth * cps + sph * sps) * w)
    xdot[1] = (cth * sps * u + (sph * sth * sps + cph * cps) * v
               + (cph * sth * sps - sph * cps) * w)
    xdot[2] = -sth * u + sph * cth * v + cph * cth * w
    # (4.5)-(4.7)
    qr = q * sph + r * cph
    xdot[6] = p + qr * sth / cth
    xdot[7] = q * cph - r * sph
    xdot[8] = qr / cth
    _body_dynamics(u, v, w, p, q, r, F, M, mass, J, Jinv, xdot, 3, 9)


@njit
def rhs_quat(xq, F, M, mass, J, Jinv, xdot):
    """Right-hand side of the quaternion-attitude 6-DoF equations (13 states).

    ``q_dot = 1/2 q (x) [0, omega]``. No normalisation term: the integrator
    renormalises after each step (:func:`normalize_quat`), which keeps the
    right-hand side the exact rigid-body one.
    """
    u = xq[3]
    v = xq[4]
    w = xq[5]
    q0 = xq[6]
    q1 = xq[7]
    q2 = xq[8]
    q3 = xq[9]
    p = xq[10]
    q = xq[11]
    r = xq[12]
    xdot[0] = ((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * u + 2.0 * (q1 * q2 - q0 * q3) * v
               + 2.0 * (q1 * q3 + q0 * q2) * w)
    xdot[1] = (2.0 * (q1 * q2 + q0 * q3) * u + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * v
               + 2.0 * (q2 * q3 - q0 * q1) * w)
    xdot[2] = (2.0 * (q1 * q3 - q0 * q2) * u + 2.0 * (q2 * q3 + q0 * q1) * v
               + (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * w)
    _body_dynamics(u, v, w, p, q, r, F, M, mass, J, Jinv, xdot, 3, 10)
    xdot[6] = 0.5 * (-q1 * p - q2 * q - q3 * r)
    xdot[7] = 0.5 * (q0 * p + q2 * r - q3 * q)
    xdot[8] = 0.5 * (q0 * q + q3 * p - q1 * r)
    xdot[9] = 0.5 * (q0 * r + q1 * q - q2 * p)


@njit
def gravity_body_euler(phi, theta, g, out):
    """Gravity acceleration (0, 0, g) NED rotated into body axes, into ``out`` (3,)."""
    cth = math.cos(theta)
    out[0] = -g * math.sin(theta)
    out[1] = g * math.sin(phi) * cth
    out[2] = g * math.cos(phi) * cth


@njit
def gravity_body_quat(q0, q1, q2, q3, g, out):
    """Gravity acceleration (0, 0, g) NED in body axes: third row of C_bn times g."""
    out[0] = g * 2.0 * (q1 * q3 - q0 * q2)
    out[1] = g * 2.0 * (q2 * q3 + q0 * q1)
    out[2] = g * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)


# --------------------------------------------------------------------------- a plain propagator


@njit
def _ballistic_rhs(x, quat, g, F_body, M_body, mass, J, Jinv, xdot, gb, Ft):
    if quat:
        gravity_body_quat(x[6], x[7], x[8], x[9], g, gb)
    else:
        gravity_body_euler(x[6], x[7], g, gb)
    for i in range(3):
        Ft[i] = F_body[i] + mass * gb[i]
    if quat:
        rhs_quat(x, Ft, M_body, mass, J, Jinv, xdot)
    else:
        rhs_euler(x, Ft, M_body, mass, J, Jinv, xdot)


@njit
def propagate(x, quat, g, F_body, M_body, mass, J, Jinv, dt, nsteps, out):
    """RK4-propagate a rigid body under uniform gravity and constant body loads.

    A reference propagator for the verification tests (torque-free tumbling,
    ballistic flight, constant-moment manoeuvres); the simulator has its own
    stepper that adds the aerodynamics.

    Parameters
    ----------
    x : (12,) Euler state or (13,) quaternion state (``quat`` True).
    g : gravity along NED down, m/s^2 (0 for none).
    F_body, M_body : (3,) constant body-axis force and moment, besides gravity.
    out : (nsteps + 1, len(x)) trajectory, ``out[0] = x``.
    """
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xt = np.empty(n)
    gb = np.empty(3)
    Ft = np.empty(3)
    xc = x.copy()
    out[0, :] = xc
    for s in range(nsteps):
        _ballistic_rhs(xc, quat, g, F_body, M_body, mass, J, Jinv, k1, gb, Ft)
        for i in range(n):
            xt[i] = xc[i] + 0.5 * dt * k1[i]
        _ballistic_rhs(xt, quat, g, F_body, M_body, mass, J, Jinv, k2, gb, Ft)
        for i in range(n):
            xt[i] = xc[i] + 0.5 * dt * k2[i]
        _ballistic_rhs(xt, quat, g, F_body, M_body, mass, J, Jinv, k3, gb, Ft)
        for i in range(n):
            xt[i] = xc[i] + dt * k3[i]
        _ballistic_rhs(xt, quat, g, F_body, M_body, mass, J, Jinv, k4, gb, Ft)
        for i in range(n):
            xc[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if quat:
            normalize_quat(xc)
        out[s + 1, :] = xc
