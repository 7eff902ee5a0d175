"""The per-tick LQ controller: error state, scheduled gains, integral action.

One class serves the three architectures of issue 4:

``thesis-force``
    The thesis' 6.1: ``tau = -K e`` with the 12-state error (Figure B.14;
    optionally plus the scheduled trim forces), output as six body forces and
    moments for the force-input airframe. Without the trim term the loop
    needs a standing error to supply the trim forces: the thesis' 5 m.
``thesis-pinv``
    The thesis' 6.2/6.3: the same ``tau``, allocated by the pseudo-inverse of
    the 6x4 control matrix (5.16), ``u = B+ tau``, then clipped. Six demands
    from four controls have no exact solution (5.7): that is the flaw the
    thesis names, and it is reproduced here on purpose.
``lq-alloc``
    Ours: the LQ is designed on the actuators (``du = -K e``) through the
    control-effectiveness matrix, with the engine lag as a design state and
    integral action on altitude and cross-track; the limit-aware
    allocator turns ``u_trim + du`` into commands inside position and rate
    limits, and each integrator stops while its channel's demand is unmet
    (anti-windup).

    With a five-input allocator (rudder, elevons, throttle, flap: the
    ``flap-secondary`` variant of ``config/control/allocation.yaml``) the split
    flap is a secondary pitch effector about its scheduled trim: the allocator
    moves it only when the elevons' box binds. The LQ still sees four inputs:
    its elevon commands are *virtual*, the real elevon plus the symmetric
    elevon that gives the pitch moment the flap adds over its trim. The flap's
    moment curve is far from linear (its slope at 30 deg is about 60 % of that
    at the 5 deg trim), so both the allocator and this conversion use the
    scheduled load curve ``D_flap``: each tick the flap's column is the curve's
    slope at the last flap command, the demand is corrected by the tangent's
    offset from the curve there (so the linear model is exact at the last
    command on every axis; the flap's operating point and preferred position
    stay its trim), and the virtual elevon carries the curve's moment at the
    new command, ``(D_M(f) - D_M(f_trim)) / (B_eL[M] + B_eR[M])``. The virtual commands are
    what the command-rate and servo states of the design carry (the flap has
    the elevons' servo), so the design's state stays consistent with the
    pitch moment actually commanded.

    Anti-windup (``lq-alloc``) is per channel: the altitude integrator holds
    while the allocator leaves longitudinal demand (X, Z or M) unmet, the
    cross-track integrator while lateral demand (Y, L or N) is unmet; "unmet"
    is more than ``unmet_threshold`` of the axis' typical magnitude (the
    allocator's axis weight, ``config/control/allocation.yaml``). A saturated
    rudder does not stop the altitude integrator, and a flap that carries the
    pitch moment but not all the lift does.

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

The error state is taken in the path frame of the reference: the position
error is rotated by the reference heading into along-track and cross-track
components, so gains designed about heading zero apply on any heading and in
the turn. Everything per tick works in preallocated arrays.
"""

from __future__ import annotations

import math

import numpy as np

from flightsw.control.schedule import GainSchedule

G0 = 9.80665

#: the allocator inputs the controller fills, in its order: the four the LQ
#: designs on, and with the flap as secondary pitch effector a fifth
BASE_INPUTS = ("rudder", "elevon_left", "elevon_right", "throttle")
FLAP_INPUTS = BASE_INPUTS + ("flap",)


def _curve_at(curve: np.ndarray, grid: np.ndarray, f: float, value: np.ndarray,
              slope: np.ndarray | None) -> None:
    """Linear interpolation of a (nf, 6) curve on a uniform ``grid`` at ``f`` (clamped).

    Fills ``value`` and, if given, ``slope`` (the segment's derivative); no allocation.
    """
    g0 = grid[0]
    dg = grid[1] - grid[0]
    n = grid.shape[0]
    k = int((f - g0) / dg)
    k = 0 if k < 0 else (n - 2 if k > n - 2 else k)
    t = f - (g0 + k * dg)
    if f < g0:
        t = 0.0
    elif f > grid[n - 1]:
        t = dg
    for r in range(6):
        s = (curve[k + 1, r] - curve[k, r]) / dg
        value[r] = curve[k, r] + s * t
        if slope is not None:
            slope[r] = s


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class FlightController:
    """Scheduled LQ with integral action and anti-windup.

    Parameters
    ----------
    schedule
        Precomputed :class:`GainSchedule` of the architecture.
    mass_kg, engine_tau_s, thrust_max_fn
        For the throttle feed-forward of climbs and descents and the engine-lag
        state estimate. ``thrust_max_fn(alt)`` is the full-throttle thrust.
    integrator_limits
        Clamp on each integral state (same order as ``schedule.integrators``).
    allocator
        Used by ``lq-alloc`` (``allocate(du, u_prev, dt)``) and ``thesis-pinv``.
    """

    def __init__(self, schedule: GainSchedule, mass_kg: float, engine_tau_s: float,
                 thrust_max_fn, integrator_limits=None, allocator=None, actuator_model=None,
                 trim_feedforward: bool = True):
        self.s = schedule
        self.arch = schedule.arch
        self.mass = mass_kg
        self.tau_e = engine_tau_s
        self.thrust_max = thrust_max_fn
        self.allocator = allocator
        # thesis architectures only: add the scheduled trim forces to -K e, or not
        # (the thesis' Figure B.14 applies -K x_error alone)
        self.trim_ff = bool(trim_feedforward)
        m, n = schedule.K.shape[2], schedule.K.shape[3]
        self.n_design = n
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
        lim = np.full(self.n_int, np.inf) if integrator_limits is None else integrator_limits
        self.z_lim = np.asarray(lim, float)
        self.out = np.zeros(m)
        self.u_cmd = np.zeros(5)
        self.du = np.zeros(4)
        self.thr_est = 0.0
        self._thr_ff = 0.0
        self._u4 = np.zeros(4)
        self._u4t = np.zeros(4)
        self.saturated = False  # some demand unmet (lq-alloc) / an input bound binds (pinv)
        self.hold_lon = False  # anti-windup: longitudinal demand unmet, altitude integrator held
        self.hold_lat = False  # lateral demand unmet, cross-track integrator held
        self.unmet = np.zeros(6)
        # flap as a secondary pitch effector (five-input allocator)
        self.flap_alloc = allocator is not None and allocator.n == 5
        if self.flap_alloc:
            names = allocator.config.inputs
            if names != FLAP_INPUTS:
                raise ValueError(f"a five-input allocation must be {FLAP_INPUTS}; got {names}")
            if schedule.D_flap.size == 0:
                raise ValueError("the schedule has no flap load curve (D_flap): rebuild it")
        self.b_flap = np.zeros(6)  # the flap's column this tick (curve slope at its last command)
        nf = schedule.flap_grid.size
        self._fgrid = schedule.flap_grid
        self._fcurve = np.zeros((nf, 6)) if nf else np.zeros((0, 6))
        self._d_prev = np.zeros(6)
        self._d_trim = np.zeros(6)
        self._d_cmd = np.zeros(6)
        self._tau5 = np.zeros(6)
        self._pref5 = np.zeros(5)
        if allocator is not None:
            cfg = allocator.config
            self._lon = np.array([cfg.axes.index(a) for a in ("X", "Z", "M") if a in cfg.axes],
                                 dtype=np.int64)
            self._lat = np.array([cfg.axes.index(a) for a in ("Y", "L", "N") if a in cfg.axes],
                                 dtype=np.int64)
            self._axis_w = cfg.axis_weight * (1.0 / cfg.unmet_threshold)
        self._B5 = np.zeros((6, 5))
        self._u5t = np.zeros(5)
        self._u5 = np.zeros(5)  # allocator's last real command: rudder, eL, eR, throttle, flap
        self._v_cmd = np.zeros(3)  # virtual rudder, eL, eR commands (the servo model's input)
        # internal model of the second-order servos (position, rate) for the
        # actuator states of the design; exact discretisation per tick
        self.act_model = actuator_model
        self.act = np.zeros((3, 2))
        self._act_phi = None
        self._int_rows = [self.s.integrators.index(k) if k in self.s.integrators else -1
                          for k in ("alt", "xtrack")]
        self.has_gust = "gust_u" in schedule.states
        self.gust = np.zeros(3)
        # command-rate design: K gives the command rate from [x; last command]
        self.has_cmd = "cmd_rudder" in schedule.states
        self._cmd_e = np.zeros(4)
        # the air-mass velocity the reference moves with (body axes): guidance's
        # capture array, bound by the chain; zero when not capturing
        self.gust_ref = np.zeros(3)

    def set_design(self, d) -> None:
        """Use the gain of an online re-design (:mod:`flightsw.control.resolve`).

        Only the gain is replaced: the trim quantities stay the schedule's,
        interpolated continuously, so a new design does not step the trim
        commands (with them replaced too, each re-design kicked the descent by
        metres). Copies into the array the tick reads: nothing allocated.
        """
        self.K[:] = d.K
        self.redesigned = True

    def reset(self, u_now: np.ndarray) -> None:
        """Start from the actuator state ``u_now`` (5), integrators empty."""
        self.z[:] = 0.0
        self.u_cmd[:] = u_now
        self._u4[0:3] = u_now[0:3]
        self._u4[3] = u_now[4]
        self._u5[0:4] = self._u4
        self._u5[4] = u_now[3]
        self._v_cmd[:] = u_now[0:3]
        self.thr_est = float(u_now[4])
        self.act[:, 0] = u_now[0:3]
        self.act[:, 1] = 0.0

    # ------------------------------------------------------------------ tick
    def step(self, x: np.ndarray, alt: float, mach: float, x_ref: np.ndarray,
             gamma_ref: float, dt: float, alpha: float = 0.0, beta: float = 0.0,
             vt: float | None = None) -> np.ndarray:
        """One control tick: :meth:`compute` then :meth:`allocate`."""
        self.compute(x, alt, mach, x_ref, gamma_ref, alpha, beta, vt)
        return self.allocate(dt)

    def compute(self, x: np.ndarray, alt: float, mach: float, x_ref: np.ndarray,
                gamma_ref: float, alpha: float = 0.0, beta: float = 0.0,
                vt: float | None = None) -> np.ndarray:
        """First half of a tick: scheduled gains and the LQ demand.

        ``x`` is the measured 12-state and ``x_ref`` the guidance reference in
        the same order (``flightsw.guidance``), ``gamma_ref`` its flight-path
        angle (for the throttle feed-forward); ``alpha``, ``beta`` and the true
        airspeed ``vt`` are the air data (for the gust feed-forward of a design
        with a disturbance model; without ``vt`` the gust is taken as zero).
        Returns the six body
        forces/moments (``thesis-force``) or the five actuator commands
        (from :meth:`allocate`).
        """
        self.s.lookup(alt, mach, self._Ks, self.x_trim, self.u_trim, self.tau_trim,
                      self.B_act)
        if not self.redesigned:
            self.K[:] = self._Ks
        if self.flap_alloc:
            self.s.lookup_flap_curve(alt, mach, self._fcurve)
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
        e[8] = _wrap(e[8])
        k = 12
        # throttle feed-forward for the flight-path angle: thrust changes by m g sin(gamma)
        tmax = self.thrust_max(alt)
        thr_ff = self.mass * G0 * math.sin(gamma_ref) / tmax if tmax > 0 else 0.0
        if self.arch == "lq-alloc":
            e[12] = self.thr_est - (self.u_trim[4] + thr_ff)
            k = 13
            if self.act_model is not None:
                for j in range(3):
                    e[k] = self.act[j, 0] - self.u_trim[j]
                    e[k + 1] = self.act[j, 1]
                    k += 2
        for i in range(self.n_int):
            e[k + i] = self.z[i]
        k += self.n_int
        if self.has_gust:
            g = self.gust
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
            k += 3
        if self.has_cmd:
            # the command actually sent last tick (after the allocator's limits),
            # about the trim and the throttle feed-forward
            c = self._cmd_e
            c[0:3] = self._u4[0:3] - self.u_trim[0:3]
            c[3] = self._u4[3] - (self.u_trim[4] + thr_ff)
            e[k:k + 4] = c
        out = self.out
        np.dot(self.K, e, out=out)
        np.negative(out, out=out)
        self._thr_ff = thr_ff
        return out

    def allocate(self, dt: float) -> np.ndarray:
        """Second half of a tick: allocation, servo/engine models, integrators."""
        out = self.out
        e = self.e
        thr_ff = self._thr_ff
        if self.arch == "thesis-force":
            # no flight-path feed-forward in the thesis (its 6.1.2 descent error)
            if self.trim_ff:
                out += self.tau_trim
            result = out
            self.saturated = False
            self.hold_lon = self.hold_lat = False
        elif self.arch == "thesis-pinv":
            if self.trim_ff:
                out += self.tau_trim
            al = self.allocator
            al.set_effectiveness(self.B_act)
            self._take(al.allocate(out, self._u4, dt))
            result = self.u_cmd
        else:
            if self.has_cmd:
                # out is the command rate: integrate it onto the last command
                self.du[:] = self._cmd_e
                self.du += dt * out
            else:
                self.du[:] = out
            self.du[3] += thr_ff
            al = self.allocator
            if self.flap_alloc:
                self._allocate_flap(dt)
            else:
                al.set_effectiveness(self.B_act)
                self._u4t[0:3] = self.u_trim[0:3]
                self._u4t[3] = self.u_trim[4]
                al.set_operating_point(self._u4t)
                self._take(al.allocate(self.du, self._u4, dt))
            result = self.u_cmd
        if self.act_model is not None:
            self._servo_step(dt)
        # engine-lag estimate from what was commanded (exact first-order step)
        if self.tau_e > 0:
            self.thr_est += (self.u_cmd[4] - self.thr_est) * (1.0 - math.exp(-dt / self.tau_e))
        else:
            self.thr_est = self.u_cmd[4]
        # integral action with conditional integration (anti-windup): hold an
        # integrator while its channel's demand is not delivered
        if self._int_rows[0] >= 0 and not self.hold_lon:
            self._integrate(self._int_rows[0], -e[2], dt)
        if self._int_rows[1] >= 0 and not self.hold_lat:
            self._integrate(self._int_rows[1], e[1], dt)
        return result

    def _servo_step(self, dt: float) -> None:
        if self._act_phi is None or self._act_dt != dt:
            from flightsw.control.lq import zoh

            wn, z = self.act_model
            A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * z * wn]])
            B = np.array([[0.0], [wn * wn]])
            self._act_phi, g = zoh(A, B, dt)
            self._act_gam = g[:, 0].copy()
            self._act_dt = dt
        ph, g = self._act_phi, self._act_gam
        for j in range(3):
            p, v, c = self.act[j, 0], self.act[j, 1], self._v_cmd[j]
            self.act[j, 0] = ph[0, 0] * p + ph[0, 1] * v + g[0] * c
            self.act[j, 1] = ph[1, 0] * p + ph[1, 1] * v + g[1] * c

    def _integrate(self, i: int, err: float, dt: float) -> None:
        z = self.z[i] + err * dt
        lim = self.z_lim[i]
        self.z[i] = lim if z > lim else (-lim if z < -lim else z)

    def _take(self, a) -> None:
        # allocator inputs: rudder, eL, eR, throttle; the flap is not allocated
        self.u_cmd[0:3] = a.u[0:3]
        self.u_cmd[3] = self.u_trim[3]  # the scheduled flap trim (zero unless designed)
        self.u_cmd[4] = a.u[3]
        self._u4[:] = a.u
        self._v_cmd[:] = a.u[0:3]
        self.unmet[:] = a.unmet
        if self.arch == "thesis-pinv":
            # six demands from four inputs: something is always unmet; the
            # thesis' loop counts as saturated when a bound binds
            self.saturated = self.hold_lon = self.hold_lat = bool(a.saturated.any())
        else:
            self._unmet_flags(a.unmet)

    def _unmet_flags(self, unmet: np.ndarray) -> None:
        w = self._axis_w
        lon = False
        for i in self._lon:
            if abs(unmet[i]) * w[i] > 1.0:
                lon = True
        lat = False
        for i in self._lat:
            if abs(unmet[i]) * w[i] > 1.0:
                lat = True
        self.hold_lon = lon
        self.hold_lat = lat
        self.saturated = lon or lat

    def _allocate_flap(self, dt: float) -> None:
        """Five-input allocation: the flap picks up the pitch moment the elevons cannot."""
        B, ut, bf = self._B5, self.u_trim, self.b_flap
        f_trim, f_prev = ut[3], self._u5[4]
        _curve_at(self._fcurve, self._fgrid, f_trim, self._d_trim, None)
        _curve_at(self._fcurve, self._fgrid, f_prev, self._d_prev, bf)
        B[:, 0:4] = self.B_act
        B[:, 4] = bf
        al = self.allocator
        al.set_effectiveness(B)
        u0 = self._u5t
        u0[0:3] = ut[0:3]
        u0[3] = ut[4]
        u0[4] = f_trim
        al.set_operating_point(u0)
        # the LQ's demand is the effect of its four (virtual) inputs; it asks
        # nothing of the flap, which prefers its trim. The flap's real effect
        # near its last command is D(f_prev) - D(f_trim) + B_f (f - f_prev)
        # = B_f (f - f_trim) + r: the allocator is given tau - r, so its model
        # is exact at f_prev on every axis and its unmet is the real one
        tau = self._tau5
        np.dot(self.B_act, self.du, out=tau)
        df = f_prev - f_trim
        for r in range(6):
            tau[r] -= self._d_prev[r] - self._d_trim[r] - bf[r] * df
        p = self._pref5
        p[0:3] = ut[0:3]
        p[0:3] += self.du[0:3]
        p[3] = ut[4] + self.du[3]
        p[4] = f_trim
        a = al.allocate_effect(self._tau5, p, self._u5, dt)
        u = a.u
        self._u5[:] = u
        self.u_cmd[0:3] = u[0:3]
        self.u_cmd[3] = u[4]
        self.u_cmd[4] = u[3]
        # the virtual elevons the LQ commanded in effect: real plus the
        # symmetric elevon of the flap's real moment over its trim
        _curve_at(self._fcurve, self._fgrid, u[4], self._d_cmd, None)
        m_el = self.B_act[4, 1] + self.B_act[4, 2]
        fe = (self._d_cmd[4] - self._d_trim[4]) / m_el if m_el != 0.0 else 0.0
        self._u4[0] = u[0]
        self._u4[1] = u[1] + fe
        self._u4[2] = u[2] + fe
        self._u4[3] = u[3]
        self._v_cmd[:] = self._u4[0:3]
        self.unmet[:] = a.unmet
        self._unmet_flags(a.unmet)
