"""The full SRC model: flight condition, loads, rigid body, fixed-step RK4.

One simulator step (``Simulator.step``) does, in this order:

1. the actuators' trajectory over the step, with the commands held: their
   positions at the start, the middle and the end of the step
   (``sim.actuators.Actuators.step_stages``, the rate, position and stuck
   limits exact at each);
2. the engine's thrust at the same three times, with the throttle and the
   density at the start of the step held (``sim.engine.engine_stages``, the
   exact solution of the lag);
3. turbulence sampled once, body axes (``sim.turbulence``);
4. one RK4 step of the rigid body (:func:`rk4_step`) whose stages see the
   surfaces and the thrust of their own time (stage 1 at ``t``, stages 2 and 3
   at ``t + dt/2``, stage 4 at ``t + dt``); the gust is held over the step.

The servo and engine states depend on the held commands only, not on the
rigid body (but for the density the engine sees, the start of the step's),
so computing their trajectory first and handing it to the stages amounts to
integrating them with the rigid body, their own part exactly rather than by
RK4: the plant has the physical lag of the servos and the engine within the
step (issue 14), the zero-order-hold coupling of ``flightsw.control.margins``' ``"physical"``
plant. (Until issue 14 the end-of-step positions and thrust were held over
the whole step, about half a step less lag.) The nav output carries the
end-of-step surface positions and thrust.

Each stage evaluates, all inside one compiled function (:func:`derivatives`):

- the air-relative velocity, thesis (4.13): ``V_air = V_b - C_nb W_ned - gust_b``;
- alpha (4.10), beta (4.11), airspeed, Mach (4.12), dynamic pressure, with the
  USSA-1976 atmosphere at ``h = -Ze``;
- the aerodynamic forces and moments about the c.g. (``sim.aero.buildup.aero_fm``);
- engine thrust along body x and its pitching moment;
- WGS84 gravity at the airframe's latitude, rotated into body axes;
- the rigid-body right-hand side (``sim.eom``), Euler or quaternion attitude.

The thesis' "force input" airframe (6.1, Figures 5.4/5.5) is the same path
with the surfaces at zero, no thrust, and the six input forces and moments
added in body axes.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sim import eom
from sim.actuators import AB_STAGES, actuators_advance
from sim.aero.buildup import G_ARMX, AeroModel, aero_fm, unpack_tables
from sim.engine import (
    N_ENGINE_PARAMS,
    P_TAU,
    P_THRUST_SL,
    engine_forces,
    engine_params,
    engine_stages,
    max_thrust,
)
from sim.gravity import GRAVITY_MODELS, airframe_gravity, gravity, gravity_code
from sim.perturb import N_AERO_FACTORS, ModelFactors, aero_factor_array
from src_common.atmosphere import isa
from src_common.config import Airframe, load_airframe
from src_common.jit import njit
from src_common.state import (
    N_ACT,
    N_NAV,
    N_STATE,
    NAV_ACT,
    NAV_ALPHA,
    NAV_ALT,
    NAV_BETA,
    NAV_CLAMP,
    NAV_MACH,
    NAV_NAMES,
    NAV_QBAR,
    NAV_T,
    NAV_THRUST,
    NAV_VT,
    NAV_X,
    THROTTLE,
)

# layout of the mass-properties vector: mass, latitude, gravity model (sim.gravity code)
MP_MASS, MP_LAT, MP_GRAVITY = 0, 1, 2
N_MP = 3
# layout of the flight-condition output of :func:`loads`
FC_ALPHA, FC_BETA, FC_VT, FC_MACH, FC_QBAR, FC_RHO, FC_SOUND, FC_G, FC_ALT = range(9)
N_FC = 9
#: how the Dryden filters start: in their stationary distribution (the default:
#: the aircraft starts inside a gust, in equilibrium with the local air), or at
#: rest (zero gust at t = 0, as Simulink's Dryden blocks that the thesis used)
TURBULENCE_STARTS = ("stationary", "rest")
# layout of the scratch vector used by the kernels: aerodynamic and engine loads
# (X, Y, Z, L, M, N), total force and moment (body, about the c.g.), weight (body)
_W_AERO, _W_ENG, _W_F, _W_M, _W_GB = 0, 6, 12, 15, 18
N_WORK = 21
#: layout of one row of :attr:`Simulator.stage_loads` (the loads of one RK4
#: stage, body axes, N and N m about the c.g.): aerodynamic X..N, engine X..N,
#: total force X, Y, Z and moment L, M, N (aero + engine + weight + external),
#: weight X, Y, Z, external X..N (the force-input airframe's inputs)
LD_AERO, LD_ENGINE, LD_FORCE, LD_MOMENT, LD_GRAVITY, LD_EXT = (
    slice(0, 6), slice(6, 12), slice(12, 15), slice(15, 18), slice(18, 21), slice(21, 27))
N_LOADS = 27
#: where in the step each RK4 stage is evaluated, in units of dt
STAGE_TIMES = (0.0, 0.5, 0.5, 1.0)
# layout of :attr:`Plant.params`: geometry, engine parameters, mass properties, J, J^-1
# (row-major), aerodynamic term factors
N_GEOM = 7
PP_GEOM = 0
PP_ENG = PP_GEOM + N_GEOM
PP_MP = PP_ENG + N_ENGINE_PARAMS
PP_J = PP_MP + N_MP
PP_JINV = PP_J + 9
PP_FA = PP_JINV + 9
N_PP = PP_FA + N_AERO_FACTORS
# layout of the simulator's workspace (:class:`Simulator`): every per-step array is a
# view of it, so that the step kernel (:func:`sim_step`) takes them as one argument
_NQ = 13  # room for the quaternion state
WS_X = 0
WS_K = WS_X + _NQ
WS_XT = WS_K + 4 * _NQ
WS_C = WS_XT + _NQ
WS_FC = WS_C + 9
WS_WORK = WS_FC + N_FC
WS_COMP = WS_WORK + N_WORK
WS_COEF = WS_COMP + 30
WS_ACT5 = WS_COEF + 6
WS_X12 = WS_ACT5 + N_ACT
WS_NAV = WS_X12 + N_STATE
WS_SL = WS_NAV + N_NAV
WS_SURF = WS_SL + 4 * N_LOADS
WS_ZSTAGES = WS_SURF + 4  # (3, 4) zeros: the force-input airframe's surfaces
WS_THRUST = WS_ZSTAGES + 12  # (3,) thrust at the start, middle, end of the step
WS_ZTHRUST = WS_THRUST + 3  # (3,) zeros
WS_EXT = WS_ZTHRUST + 3
WS_WIND = WS_EXT + 6
WS_GUST = WS_WIND + 3
WS_T = WS_GUST + 3  # the engine's thrust state, N
N_WS = WS_T + 1

# slices are not numba constants; their starts are
_NAV_X0 = NAV_X.start
_NAV_ACT0 = NAV_ACT.start


# --------------------------------------------------------------------------- kernels


@njit
def air_data(x, quat, wind_ned, gust_b, C, fc):
    """Flight condition (4.10)-(4.13) of a state, into ``fc`` (``FC_*`` layout).

    ``C`` (3x3) is filled with the body-to-NED matrix of the state's attitude.
    Airspeed is floored at 1e-6 m/s for the angles, so a body at rest in still
    air gives alpha = beta = 0 rather than NaN.
    """
    if quat:
        eom.dcm_from_quat(x[6], x[7], x[8], x[9], C)
    else:
        eom.dcm_from_euler(x[6], x[7], x[8], C)
    wn = wind_ned[0]
    we = wind_ned[1]
    wd = wind_ned[2]
    # (4.13): body velocity minus the wind rotated NED -> body (C^T) minus the gust
    ua = x[3] - (C[0, 0] * wn + C[1, 0] * we + C[2, 0] * wd) - gust_b[0]
    va = x[4] - (C[0, 1] * wn + C[1, 1] * we + C[2, 1] * wd) - gust_b[1]
    wa = x[5] - (C[0, 2] * wn + C[1, 2] * we + C[2, 2] * wd) - gust_b[2]
    vt = math.sqrt(ua * ua + va * va + wa * wa)
    alt = -x[2]
    _, _, rho, sound = isa(alt)
    fc[FC_ALPHA] = math.atan2(wa, ua)  # (4.10), quadrant-correct
    s = va / vt if vt > 1e-6 else 0.0
    fc[FC_BETA] = math.asin(min(1.0, max(-1.0, s)))  # (4.11)
    fc[FC_VT] = vt
    fc[FC_MACH] = vt / sound  # (4.12)
    fc[FC_QBAR] = 0.5 * rho * vt * vt
    fc[FC_RHO] = rho
    fc[FC_SOUND] = sound
    fc[FC_ALT] = alt


@njit
def loads(x, quat, surf, thrust, wind_ned, gust_b, tabs, geom, eng, C, fc, work, comp, coef,
          fa):
    """Aerodynamic plus engine forces and moments about the c.g., body axes.

    Fills ``work[0:6]`` with the aerodynamic and ``work[6:12]`` with the
    engine loads (X, Y, Z, L, M, N) and ``fc`` with the flight condition.
    ``fa``: the aerodynamic term factors (``sim.perturb``; ones = nominal).
    Returns the aerodynamic clamp mask.
    """
    air_data(x, quat, wind_ned, gust_b, C, fc)
    ip = 10 if quat else 9
    mask = aero_fm(tabs, geom, fc[FC_ALPHA], fc[FC_BETA], fc[FC_VT], fc[FC_MACH], fc[FC_ALT],
                   surf, x[ip], x[ip + 1], x[ip + 2], fc[FC_QBAR], work[_W_AERO:_W_AERO + 6],
                   comp, coef, fa)
    engine_forces(thrust, eng, work[_W_ENG:_W_ENG + 6])
    return mask


@njit
def derivatives(x, quat, surf, thrust, ext, wind_ned, gust_b, tabs, geom, eng, mp, J, Jinv,
                xdot, C, fc, work, comp, coef, fa):
    """State derivative of the full model; returns the aerodynamic clamp mask.

    Parameters
    ----------
    x : (12,) thesis-order Euler state, or (13,) quaternion state when ``quat``.
    surf : (4,) surface positions, rad. thrust : N.
    ext : (6,) extra body forces and moments added to the loads (the force-input
        airframe's inputs; zeros otherwise).
    wind_ned : (3,) steady wind, NED. gust_b : (3,) turbulence, body axes.
    tabs, geom : the aerodynamic model's kernel data. eng : engine parameters.
    mp : [mass, latitude rad, gravity model code] (``MP_*``). J, Jinv : inertia
    tensor and inverse. fa : aerodynamic term factors (``sim.perturb``).
    xdot : output. C, fc, work, comp, coef : scratch (see :func:`loads`); on
    return ``work`` holds this evaluation's loads (``_W_*`` layout).
    """
    mask = loads(x, quat, surf, thrust, wind_ned, gust_b, tabs, geom, eng, C, fc, work,
                 comp, coef, fa)
    # gravity at this stage's altitude, by the selected model (sim.gravity)
    g = gravity(int(mp[MP_GRAVITY]), fc[FC_ALT], mp[MP_LAT])
    fc[FC_G] = g
    mass = mp[MP_MASS]
    for i in range(3):
        # gravity (0, 0, g) NED in body axes is g times the third row of C_bn
        wg = mass * g * C[2, i]
        work[_W_GB + i] = wg
        work[_W_F + i] = (work[_W_AERO + i] + work[_W_ENG + i] + ext[i] + wg)
        work[_W_M + i] = work[_W_AERO + 3 + i] + work[_W_ENG + 3 + i] + ext[3 + i]
    F = work[_W_F:_W_F + 3]
    M = work[_W_M:_W_M + 3]
    if quat:
        eom.rhs_quat(x, F, M, mass, J, Jinv, xdot)
    else:
        eom.rhs_euler(x, F, M, mass, J, Jinv, xdot)
    return mask


@njit
def _store_loads(work, ext, sl, k):
    """Row ``k`` of the stage loads (``LD_*`` layout) from a stage's ``work`` and ``ext``."""
    for i in range(21):
        sl[k, i] = work[i]
    for i in range(6):
        sl[k, 21 + i] = ext[i]


@njit
def rk4_step(x, quat, dt, t, surf, thrust, ext, wind_ned, gust_b, tabs, geom, eng, mp, J, Jinv,
             k, xt, C, fc, work, comp, coef, act5, x12, nav, fa, sl):
    """Advance ``x`` in place by one classical RK4 step; fill ``x12`` and ``nav``.

    ``surf`` (3, 4) and ``thrust`` (3,) are the surface positions and the
    thrust at ``t``, ``t + dt/2`` and ``t + dt`` (the actuators' and the
    engine's trajectory over the step, :meth:`sim.actuators.Actuators.step_stages`,
    :func:`sim.engine.engine_stages`): stage 1 sees row 0, stages 2 and 3 row 1,
    stage 4 row 2, so the surfaces and the thrust move within the step as the
    physical plant's do (issue 14). ``ext`` and the gust are held over the
    step. ``k`` is (4, n) and ``xt`` (n,) scratch. The quaternion is
    renormalised after the step. ``nav`` gets the src_common.state layout at
    the new state and time ``t + dt``, with the end-of-step thrust (``act5``
    holds the end-of-step surfaces); its clamp entry is the OR of the four
    stages' masks. ``fa``: aerodynamic term factors. ``sl`` (4, N_LOADS)
    receives each stage's loads (``LD_*`` layout; stage times
    :data:`STAGE_TIMES`). Returns the clamp mask.
    """
    n = x.shape[0]
    k1 = k[0]
    k2 = k[1]
    k3 = k[2]
    k4 = k[3]
    mask = derivatives(x, quat, surf[0], thrust[0], ext, wind_ned, gust_b, tabs, geom, eng, mp,
                       J, Jinv, k1, C, fc, work, comp, coef, fa)
    _store_loads(work, ext, sl, 0)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    mask |= derivatives(xt, quat, surf[1], thrust[1], ext, wind_ned, gust_b, tabs, geom, eng,
                        mp, J, Jinv, k2, C, fc, work, comp, coef, fa)
    _store_loads(work, ext, sl, 1)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    mask |= derivatives(xt, quat, surf[1], thrust[1], ext, wind_ned, gust_b, tabs, geom, eng,
                        mp, J, Jinv, k3, C, fc, work, comp, coef, fa)
    _store_loads(work, ext, sl, 2)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    mask |= derivatives(xt, quat, surf[2], thrust[2], ext, wind_ned, gust_b, tabs, geom, eng,
                        mp, J, Jinv, k4, C, fc, work, comp, coef, fa)
    _store_loads(work, ext, sl, 3)
    h6 = dt / 6.0
    for i in range(n):
        x[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if quat:
        eom.normalize_quat(x)
        eom.state_quat_to_euler(x, x12)
    else:
        for i in range(12):
            x12[i] = x[i]
    fill_nav(x, quat, t + dt, thrust[2], wind_ned, gust_b, act5, mask, C, fc, x12, nav)
    return mask


@njit
def sim_step(u, ws, ab, pp, tab_f, tab_i, n, quat, force_input, dt, t, idle):
    """One simulator step in one compiled call: actuators, engine, RK4, nav.

    ``u``: the command (5,) [surfaces rad, throttle], or the six body forces
    and moments of the force-input airframe (``force_input``). ``ws``: the
    simulator's workspace (``WS_*`` layout), its turbulence already sampled into
    the gust slot; ``ab``: the actuator buffer (``sim.actuators.AB_*``); ``pp``:
    the plant's parameters (``PP_*``); ``tab_f``, ``tab_i``: the aerodynamic
    tables packed (:func:`sim.aero.buildup.pack_tables`); ``n``:
    12 (Euler) or 13 (quaternion) states. Does what
    :meth:`sim.actuators.Actuators.step_stages`, :func:`sim.engine.engine_stages`
    (throttle clipped to ``[idle, 1]``, density at the start of the step) and
    :func:`rk4_step` do, in that order, on views of these buffers; returns the
    clamp mask.
    """
    tabs = unpack_tables(tab_f, tab_i)
    x = ws[WS_X:WS_X + n]
    k = ws[WS_K:WS_K + 4 * n].reshape((4, n))
    xt = ws[WS_XT:WS_XT + n]
    C = ws[WS_C:WS_C + 9].reshape((3, 3))
    fc = ws[WS_FC:WS_FC + N_FC]
    work = ws[WS_WORK:WS_WORK + N_WORK]
    comp = ws[WS_COMP:WS_COMP + 30].reshape((6, 5))
    coef = ws[WS_COEF:WS_COEF + 6]
    act5 = ws[WS_ACT5:WS_ACT5 + N_ACT]
    x12 = ws[WS_X12:WS_X12 + N_STATE]
    nav = ws[WS_NAV:WS_NAV + N_NAV]
    sl = ws[WS_SL:WS_SL + 4 * N_LOADS].reshape((4, N_LOADS))
    ext = ws[WS_EXT:WS_EXT + 6]
    wind = ws[WS_WIND:WS_WIND + 3]
    gust = ws[WS_GUST:WS_GUST + 3]
    geom = pp[PP_GEOM:PP_GEOM + N_GEOM]
    eng = pp[PP_ENG:PP_ENG + N_ENGINE_PARAMS]
    mp = pp[PP_MP:PP_MP + N_MP]
    J = pp[PP_J:PP_J + 9].reshape((3, 3))
    Jinv = pp[PP_JINV:PP_JINV + 9].reshape((3, 3))
    fa = pp[PP_FA:PP_FA + N_AERO_FACTORS]
    if force_input:
        for i in range(6):
            ext[i] = u[i]
        surf = ws[WS_ZSTAGES:WS_ZSTAGES + 12].reshape((3, 4))
        thrust = ws[WS_ZTHRUST:WS_ZTHRUST + 3]
    else:
        actuators_advance(ab, u)
        surf = ab[AB_STAGES:AB_STAGES + 12].reshape((3, 4))
        for i in range(4):
            ws[WS_SURF + i] = surf[2, i]
            act5[i] = surf[2, i]
        # the engine clips the throttle to [idle, 1] (as Python's min(1, max(idle, u)));
        # nav reports what it uses
        thr = u[THROTTLE]
        if not thr > idle:
            thr = idle
        if not thr < 1.0:
            thr = 1.0
        act5[THROTTLE] = thr
        thrust = ws[WS_THRUST:WS_THRUST + 3]
        # density at the start of the step (fc holds the last nav evaluation)
        ws[WS_T] = engine_stages(ws[WS_T], thr, fc[FC_RHO], dt, eng, thrust)
    return rk4_step(x, quat, dt, t, surf, thrust, ext, wind, gust, tabs, geom, eng, mp, J, Jinv,
                    k, xt, C, fc, work, comp, coef, act5, x12, nav, fa, sl)


@njit
def fill_nav(x, quat, t, thrust, wind_ned, gust_b, act5, mask, C, fc, x12, nav):
    """The navigation/air-data output vector (src_common.state layout) of a state."""
    air_data(x, quat, wind_ned, gust_b, C, fc)
    nav[NAV_T] = t
    for i in range(12):
        nav[_NAV_X0 + i] = x12[i]
    nav[NAV_ALPHA] = fc[FC_ALPHA]
    nav[NAV_BETA] = fc[FC_BETA]
    nav[NAV_VT] = fc[FC_VT]
    nav[NAV_MACH] = fc[FC_MACH]
    nav[NAV_ALT] = fc[FC_ALT]
    nav[NAV_QBAR] = fc[FC_QBAR]
    nav[NAV_THRUST] = thrust
    for i in range(5):
        nav[_NAV_ACT0 + i] = act5[i]
    nav[NAV_CLAMP] = mask


# --------------------------------------------------------------------------- plant


class Plant:
    """The airframe's physics as callable kernels, without time or actuator state.

    Shared by :class:`Simulator`, :mod:`sim.trim` and :mod:`sim.linearize`, so
    that all three evaluate exactly the same equations.

    Parameters
    ----------
    airframe : Airframe
    aero : an :class:`~sim.aero.buildup.AeroModel` to share (tables are never copied).
    factors : model perturbation (:class:`sim.perturb.ModelFactors`); ``None``
        is the nominal model. Change it later with :meth:`set_factors`.
    gravity : gravity model, one of :data:`sim.gravity.GRAVITY_MODELS`; ``None``
        reads the airframe config's ``gravity`` key (default ``"wgs84"``).
    """

    def __init__(self, airframe: Airframe, aero: AeroModel | None = None,
                 factors: ModelFactors | None = None, gravity: str | None = None):
        self.airframe = airframe
        self.aero = aero if aero is not None else AeroModel.load(airframe)
        self.tabs = self.aero.tabs
        self.tab_f, self.tab_i = self.aero.tables.packed
        # the nominal values; the kernel arrays below are these times the factors
        self._geom0 = self.aero.geom.copy()
        if self._geom0.shape != (N_GEOM,):
            raise ValueError(f"aero geometry vector of shape {self._geom0.shape}, "
                             f"expected ({N_GEOM},)")
        self._eng0 = engine_params(airframe.engine)
        self._J0 = np.ascontiguousarray(airframe.inertia_kgm2, dtype=float).copy()
        self.gravity_model = airframe_gravity(airframe) if gravity is None else gravity
        code = gravity_code(self.gravity_model, "gravity")
        # the kernel arrays are views of one buffer (``PP_*`` layout), so that the
        # simulator's step kernel takes them as one argument; edited in place only
        self.params = pp = np.zeros(N_PP)
        self.geom = pp[PP_GEOM:PP_GEOM + N_GEOM]
        self.eng = pp[PP_ENG:PP_ENG + N_ENGINE_PARAMS]
        self.mp = pp[PP_MP:PP_MP + N_MP]
        self.J = pp[PP_J:PP_J + 9].reshape(3, 3)
        self.Jinv = pp[PP_JINV:PP_JINV + 9].reshape(3, 3)
        self.fa = pp[PP_FA:PP_FA + N_AERO_FACTORS]
        self.geom[:] = self._geom0
        self.eng[:] = self._eng0
        self.mp[:] = [airframe.mass_kg, math.radians(airframe.latitude_deg), float(code)]
        self.J[:] = self._J0
        self.Jinv[:] = np.linalg.inv(self.J)
        self.fa[:] = aero_factor_array(None)
        self.factors = ModelFactors()
        if factors is not None:
            self.set_factors(factors)
        self._C = np.zeros((3, 3))
        self._fc = np.zeros(N_FC)
        self._work = np.zeros(N_WORK)
        self._comp = np.zeros((6, 5))
        self._coef = np.zeros(6)
        self._zero3 = np.zeros(3)
        self._zero4 = np.zeros(4)
        self._zero6 = np.zeros(6)

    def set_factors(self, factors: ModelFactors | None) -> None:
        """Apply a model perturbation in place (``None``: back to nominal).

        Updates the kernels' arrays (aerodynamic term factors, mass, inertia
        and its inverse, the moment reference's arm to the c.g., engine
        thrust and time constant); no table is rebuilt or copied. See
        docs/simulator.md, "Perturbed models", for each factor's meaning.
        """
        f = ModelFactors() if factors is None else factors
        if not isinstance(f, ModelFactors):
            raise TypeError(f"factors must be a sim.perturb.ModelFactors, got {type(f)}")
        af = self.airframe
        self.fa[:] = aero_factor_array(f)
        self.mp[MP_MASS] = af.mass_kg * f.mass
        self.J[:] = self._J0 * f.inertia
        self.Jinv[:] = np.linalg.inv(self.J)
        # the arm runs from the c.g. to the moment reference: a c.g. moved
        # forward by d shortens its x component by d
        self.geom[:] = self._geom0
        self.geom[G_ARMX] = self._geom0[G_ARMX] - f.cg_x_offset_m
        self.eng[:] = self._eng0
        self.eng[P_THRUST_SL] = self._eng0[P_THRUST_SL] * f.thrust
        self.eng[P_TAU] = self._eng0[P_TAU] * f.engine_lag
        self.factors = f

    @classmethod
    def from_name(cls, name_or_path: str | Path) -> Plant:
        """Plant of an airframe config name or path (``src_common.config.load_airframe``)."""
        return cls(load_airframe(name_or_path))

    def _vec(self, v: Any, n: int, default: np.ndarray) -> np.ndarray:
        if v is None:
            return default
        return np.ascontiguousarray(v, dtype=float).reshape(n)

    def derivatives(self, x: np.ndarray, surf: np.ndarray, thrust: float,
                    ext: np.ndarray | None = None, wind_ned: np.ndarray | None = None,
                    gust_b: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """``(xdot, clamp_mask)`` of a 12-state (Euler) or 13-state (quaternion)."""
        x = np.ascontiguousarray(x, dtype=float)
        xdot = np.empty_like(x)
        m = derivatives(x, x.size == eom.N_QSTATE, self._vec(surf, 4, self._zero4),
                        float(thrust), self._vec(ext, 6, self._zero6),
                        self._vec(wind_ned, 3, self._zero3), self._vec(gust_b, 3, self._zero3),
                        self.tabs, self.geom, self.eng, self.mp, self.J, self.Jinv, xdot,
                        self._C, self._fc, self._work, self._comp, self._coef, self.fa)
        return xdot, int(m)

    def loads(self, x: np.ndarray, surf: np.ndarray, thrust: float,
              wind_ned: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """Aero + engine loads (6,), flight condition (``FC_*``), clamp mask of a 12-state."""
        x = np.ascontiguousarray(x, dtype=float)
        m = loads(x, x.size == eom.N_QSTATE, self._vec(surf, 4, self._zero4), float(thrust),
                  self._vec(wind_ned, 3, self._zero3), self._zero3, self.tabs, self.geom,
                  self.eng, self._C, self._fc, self._work, self._comp, self._coef, self.fa)
        fm = self._work[_W_AERO:_W_AERO + 6] + self._work[_W_ENG:_W_ENG + 6]
        return fm, self._fc.copy(), int(m)

    def gravity_body(self, x: np.ndarray) -> np.ndarray:
        """Weight m g in body axes (N) of a 12-state."""
        g = gravity(int(self.mp[MP_GRAVITY]), -float(x[2]), float(self.mp[MP_LAT]))
        gb = np.empty(3)
        eom.gravity_body_euler(float(x[6]), float(x[7]), g, gb)
        return self.mp[MP_MASS] * gb

    def max_thrust(self, alt: float) -> float:
        """Full-throttle steady thrust at an altitude (N)."""
        return float(max_thrust(isa(float(alt))[2], self.eng))

    def throttle_for(self, thrust: float, alt: float) -> float:
        """Throttle whose steady thrust is ``thrust`` at ``alt`` (not clipped)."""
        return float(thrust) / self.max_thrust(alt)


def plant_of(obj: Any) -> Plant:
    """A :class:`Plant` from a Simulator, a Plant, an Airframe or an airframe name/path."""
    if isinstance(obj, Plant):
        return obj
    if isinstance(obj, Simulator):
        return obj.plant
    if isinstance(obj, Airframe):
        return Plant(obj)
    if isinstance(obj, (str, Path)):
        return Plant(load_airframe(obj))
    raise TypeError(f"expected a Simulator, Plant, Airframe or airframe name, got {type(obj)}")


# --------------------------------------------------------------------------- simulator


class Simulator:
    """The SRC airframe model stepped at a fixed ``dt`` with RK4.

    Parameters
    ----------
    airframe : Airframe, or a name/path for :func:`src_common.config.load_airframe`.
    dt : step, s.
    turbulence : ``'none'`` or a Dryden level understood by
        :class:`sim.turbulence.DrydenTurbulence` (e.g. ``'light'``, ``'moderate'``,
        ``'severe'``).
    seed : turbulence seed.
    turbulence_start : ``'stationary'`` or ``'rest'`` (:data:`TURBULENCE_STARTS`).
    wind_ned : steady wind (m/s, NED: the velocity of the air).
    attitude : ``'euler'`` (thesis) or ``'quaternion'`` (all attitudes).
    actuator_mode : ``None`` for the airframe's, or ``'instant'`` / ``'realistic'``.
    force_input : the thesis' force-input airframe: :meth:`step` takes the six
        body forces and moments (X, Y, Z, L, M, N) instead of controls; aero with
        all surfaces at zero, no thrust.
    factors : model perturbation (:class:`sim.perturb.ModelFactors`), ``None``
        for the nominal model; change it with :meth:`set_factors`.
    gravity : gravity model (:data:`sim.gravity.GRAVITY_MODELS`: ``'wgs84'``,
        the thesis' Taylor series, ``'point_mass'``, ``'j2'``); ``None`` reads
        the airframe config's ``gravity`` key (default ``'wgs84'``).
    loads_hook : optional callable ``hook(t0, stage_loads)`` called once per
        step, after the step, with the step's start time and the (4, N_LOADS)
        loads of its four RK4 stages (:attr:`stage_loads`, ``LD_*`` layout,
        stages at ``t0 + STAGE_TIMES * dt``; the array is reused: copy it to
        keep it). Without a hook nothing is called; the array is filled anyway.

    Attributes
    ----------
    t : simulated time, s. stage_loads : (4, N_LOADS) loads of the last step's
    RK4 stages (body axes, about the c.g.). x : (12,) thesis-order state (Euler even in quaternion
    mode). nav : (N_NAV,) src_common.state layout. surfaces : (4,) actuator positions,
    rad. thrust : N. clamp_mask : aero table clamp bits of the last step.
    stuck : (4,) bool, the surfaces stuck now (:meth:`stick_surface`).

    Failure injection: :meth:`stick_surface` sticks a surface at the position it
    has at a given simulated time (now by default): from then on it is held
    there (``sim.actuators.Actuators.stick``). The schedule survives
    :meth:`reset` (which frees the surfaces and re-arms it), so a flight
    restarted from ``t = 0`` sticks the surface again at the same time.
    """

    def __init__(self, airframe: Airframe | str | Path = "default", dt: float = 0.01,
                 turbulence: str = "none", seed: int = 0,
                 wind_ned: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
                 attitude: str = "euler", actuator_mode: str | None = None,
                 force_input: bool = False, aero: AeroModel | None = None,
                 turbulence_start: str = "stationary", factors: ModelFactors | None = None,
                 gravity: str | None = None, loads_hook: Any = None):
        if turbulence_start not in TURBULENCE_STARTS:
            raise ValueError(f"turbulence_start must be one of {TURBULENCE_STARTS}, "
                             f"got {turbulence_start!r}")
        if not isinstance(airframe, Airframe):
            airframe = load_airframe(airframe)
        if attitude not in ("euler", "quaternion"):
            raise ValueError(f"attitude must be 'euler' or 'quaternion', got {attitude!r}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.airframe = airframe
        self.plant = Plant(airframe, aero, gravity=gravity)
        if loads_hook is not None and not callable(loads_hook):
            raise TypeError(f"loads_hook must be callable, got {type(loads_hook)}")
        self.loads_hook = loads_hook
        # every per-step array is a view of one workspace (``WS_*`` layout)
        self._ws = ws = np.zeros(N_WS)
        self.stage_loads = ws[WS_SL:WS_SL + 4 * N_LOADS].reshape(4, N_LOADS)
        self.dt = float(dt)
        self.quat = attitude == "quaternion"
        self.attitude = attitude
        self.force_input = bool(force_input)
        self.turbulence = turbulence
        self.turbulence_start = turbulence_start
        self.seed = int(seed)
        self._wind = ws[WS_WIND:WS_WIND + 3]
        self.wind_ned = wind_ned
        act_cfg = airframe.actuators
        if actuator_mode is not None:
            act_cfg = dataclasses.replace(act_cfg, mode=actuator_mode)
        from sim.actuators import Actuators

        self._actuators = Actuators(act_cfg, self.dt)
        self._ab = self._actuators.buffer
        if factors is not None:
            self.plant.set_factors(factors)
            self._actuators.set_factors(factors.actuator_rate, factors.actuator_bandwidth)
        self._stick_at = np.full(4, math.inf)  # scheduled stick time per surface, s
        self._stick_armed = False
        self._turb = None
        self._n = n = eom.N_QSTATE if self.quat else N_STATE
        self._x = ws[WS_X:WS_X + n]
        self._x12 = ws[WS_X12:WS_X12 + N_STATE]
        self._k = ws[WS_K:WS_K + 4 * n].reshape(4, n)
        self._xt = ws[WS_XT:WS_XT + n]
        self._C = ws[WS_C:WS_C + 9].reshape(3, 3)
        self._fc = ws[WS_FC:WS_FC + N_FC]
        self._work = ws[WS_WORK:WS_WORK + N_WORK]
        self._comp = ws[WS_COMP:WS_COMP + 30].reshape(6, 5)
        self._coef = ws[WS_COEF:WS_COEF + 6]
        self._surf = ws[WS_SURF:WS_SURF + 4]
        self._zero_surf = np.zeros(4)
        self._thrust_stages = ws[WS_THRUST:WS_THRUST + 3]  # thrust at start, middle, end
        self._act5 = ws[WS_ACT5:WS_ACT5 + N_ACT]
        self._ext = ws[WS_EXT:WS_EXT + 6]
        self._gust = ws[WS_GUST:WS_GUST + 3]
        self.nav = ws[WS_NAV:WS_NAV + N_NAV]
        self.t = 0.0
        self.thrust = 0.0
        self.clamp_mask = 0
        self._default_trim = None
        self.start_flap = 0.0  # rad: the split flap held in the default trim
        self._idle = float(airframe.engine.idle_throttle)
        self.reset()

    # ------------------------------------------------------------------ state

    @property
    def thrust(self) -> float:
        """Engine thrust, N (the end of the last step)."""
        return float(self._ws[WS_T])

    @thrust.setter
    def thrust(self, value: float) -> None:
        self._ws[WS_T] = value

    @property
    def wind_ned(self) -> np.ndarray:
        """Steady wind, m/s NED (the live array; assigning a 3-vector sets it)."""
        return self._wind

    @wind_ned.setter
    def wind_ned(self, value) -> None:
        self._wind[:] = np.asarray(value, dtype=float).reshape(3)

    @property
    def x(self) -> np.ndarray:
        """Thesis-order 12-state (a copy)."""
        return self._x12.copy()

    @property
    def x_internal(self) -> np.ndarray:
        """The integrated state: 12 (Euler) or 13 (quaternion) entries (a copy)."""
        return self._x.copy()

    @property
    def surfaces(self) -> np.ndarray:
        """Actuator positions [rudder, elevon_left, elevon_right, flap], rad (a copy)."""
        return self._surf.copy()

    @property
    def throttle(self) -> float:
        return float(self._act5[THROTTLE])

    @property
    def stuck(self) -> np.ndarray:
        """Surfaces stuck now (rudder, elevon_left, elevon_right, flap; a copy)."""
        return self._actuators.stuck.copy()

    @property
    def stuck_position(self) -> np.ndarray:
        """Where each stuck surface is held, rad (meaningful where :attr:`stuck`; a copy)."""
        return self._actuators.stuck_position.copy()

    def stick_surface(self, surface: int | str, at_s: float | None = None) -> None:
        """Stick ``surface`` (index 0..3 or name) at its position at simulated time ``at_s``.

        ``None``: now. A time in the future is applied at the start of the
        first step at or after it (half a step of tolerance), at the position
        the surface has reached then. Raises ValueError for an unknown
        surface, a non-finite or negative time, or a force-input simulator.
        """
        from sim.actuators import surface_index

        i = surface_index(surface)
        if self.force_input:
            raise ValueError("a force-input simulator has no surfaces to stick")
        t = self.t if at_s is None else float(at_s)
        if not (math.isfinite(t) and t >= 0.0):
            raise ValueError(f"stick time must be a finite time >= 0 s, got {at_s!r}")
        self._stick_at[i] = t
        self._stick_armed = True
        self._apply_sticks()

    def unstick_surface(self, surface: int | str) -> None:
        """Cancel a scheduled stick and free the surface if it is stuck."""
        from sim.actuators import surface_index

        i = surface_index(surface)
        self._stick_at[i] = math.inf
        self._actuators.unstick(i)

    def _apply_sticks(self) -> None:
        act = self._actuators
        pending = False
        for i in range(4):
            if act.stuck[i] or self._stick_at[i] == math.inf:
                continue
            if self.t >= self._stick_at[i] - 0.5 * self.dt:
                act.stick(i)
            else:
                pending = True
        self._stick_armed = pending

    @property
    def factors(self) -> ModelFactors:
        """The model perturbation in force (nominal: ``ModelFactors()``)."""
        return self.plant.factors

    @property
    def gravity_model(self) -> str:
        """The gravity model (:data:`sim.gravity.GRAVITY_MODELS`)."""
        return self.plant.gravity_model

    def set_factors(self, factors: ModelFactors | None) -> None:
        """Apply a model perturbation (``None``: nominal) from the next step on.

        Aerodynamics, mass properties and engine change in the plant's arrays
        (:meth:`Plant.set_factors`), the actuators' rate limit and natural
        frequency in :class:`sim.actuators.Actuators`; no table is rebuilt.
        The state is kept (positions, rates, thrust, turbulence): call
        :meth:`reset` afterwards to start from the perturbed model's trim
        (the cached default trim is dropped).
        """
        self.plant.set_factors(factors)
        f = self.plant.factors
        self._actuators.set_factors(f.actuator_rate, f.actuator_bandwidth)
        self._default_trim = None

    def set_start_flap(self, flap_rad: float) -> None:
        """Hold the split flap at ``flap_rad`` in the default trim (the start of a
        :meth:`reset` without ``x0``): the aircraft starts trimmed as the flight
        software's design trims it (``ours-gust`` deploys the flap for pitch trim).
        Takes effect at the next :meth:`reset`.

        Raises ValueError (one line) outside the flap's travel.
        """
        lo, hi = self.airframe.actuators.flap_min_rad, self.airframe.actuators.flap_max_rad
        if not (math.isfinite(flap_rad) and lo <= flap_rad <= hi):
            raise ValueError(f"start flap must be within the flap's travel {math.degrees(lo):g}.."
                             f"{math.degrees(hi):g} deg, got {math.degrees(flap_rad)!r} deg")
        if flap_rad != self.start_flap:
            self.start_flap = float(flap_rad)
            self._default_trim = None

    def default_trim(self):
        """Level trim at 5000 m, 140 m/s (thesis (5.12)), the flap at :attr:`start_flap`;
        computed once per simulator."""
        if self._default_trim is None:
            from sim.trim import trim

            self._default_trim = trim(self.plant, alt=5000.0, tas=140.0, flap=self.start_flap)
        return self._default_trim

    def _start_turbulence(self, seed: int) -> None:
        if self.turbulence in (None, "none", "off"):
            self._turb = None
            return
        from sim.turbulence import DrydenTurbulence

        self._turb = DrydenTurbulence(self.turbulence, seed, self.dt,
                                      stationary_start=self.turbulence_start == "stationary")

    def reset(self, x0: np.ndarray | None = None, u0: np.ndarray | None = None,
              thrust0: float | None = None, seed: int | None = None) -> None:
        """Restart at ``t = 0``.

        Parameters
        ----------
        x0 : (12,) thesis-order state; default: level trim at 5000 m, 140 m/s
            airspeed (with a steady wind, the ground-relative body velocity is
            the trim's air-relative one plus the wind).
        u0 : (5,) initial actuator positions and throttle; default the trim's
            when ``x0`` is defaulted, else zeros.
        thrust0 : initial thrust, N; default the steady thrust of ``u0``'s
            throttle at ``x0``'s altitude (the trim thrust for the default).
        seed : turbulence seed (default: the constructor's).

        With turbulence, the first gust of the record is drawn here and added
        to the body velocity, so the aircraft starts in equilibrium with the
        air around it (``x0`` is air-relative, like a trim). With
        ``turbulence_start="rest"`` the Dryden filters start from rest (as
        Simulink's Dryden blocks, which the thesis used): the gust is zero at
        ``t = 0`` and builds up over a few ``L / V``.
        """
        if seed is not None:
            self.seed = int(seed)
        if x0 is None:
            tr = self.default_trim()
            x12 = tr.x0.copy()
            C = np.empty((3, 3))
            eom.dcm_from_euler(x12[6], x12[7], x12[8], C)
            x12[3:6] += C.T @ self.wind_ned
            if u0 is None:
                u0 = tr.u0
            if thrust0 is None:
                thrust0 = tr.thrust
        else:
            x12 = np.asarray(x0, dtype=float).reshape(N_STATE).copy()
        u0 = np.zeros(N_ACT) if u0 is None else np.asarray(u0, dtype=float).reshape(N_ACT)
        if self.force_input:
            thrust0 = 0.0
        elif thrust0 is None:
            thrust0 = self.plant.max_thrust(-x12[2]) * float(
                np.clip(u0[THROTTLE], self.airframe.engine.idle_throttle, 1.0))
        self.t = 0.0
        self.thrust = float(thrust0)
        if self.quat:
            eom.state_euler_to_quat(x12, self._x)
        else:
            self._x[:] = x12
        self._x12[:] = x12
        self._actuators.reset(np.array(u0[:4], dtype=float))
        self._stick_armed = bool(np.isfinite(self._stick_at).any())
        self._surf[:] = 0.0 if self.force_input else u0[:4]
        self._act5[:4] = self._surf
        self._act5[THROTTLE] = 0.0 if self.force_input else float(u0[THROTTLE])
        self._ext[:] = 0.0
        self._gust[:] = 0.0
        self._gust_ready = False
        self._start_turbulence(self.seed)
        # from rest the gust at t = 0 is zero: the first step draws the first one
        if self._turb is not None and self.turbulence_start == "stationary":
            # Start inside the first gust of the record, in equilibrium with the
            # local air: the air-relative state is the requested one (a trim
            # stays a trim), the inertial velocity carries the gust. Starting
            # with the gust absent from the first nav sample and present in the
            # first step would be a step gust no atmosphere has.
            air_data(self._x, self.quat, self.wind_ned, self._gust, self._C, self._fc)
            self._gust[:] = self._turb.step(self._fc[FC_ALT], self._fc[FC_VT])
            self._gust_ready = True
            x12[3:6] += self._gust
            if self.quat:
                eom.state_euler_to_quat(x12, self._x)
            else:
                self._x[:] = x12
            self._x12[:] = x12
        self.clamp_mask = 0
        fill_nav(self._x, self.quat, 0.0, self.thrust, self.wind_ned, self._gust, self._act5, 0,
                 self._C, self._fc, self._x12, self.nav)

    # ------------------------------------------------------------------ stepping

    def step(self, u_cmd: np.ndarray) -> np.ndarray:
        """Advance one ``dt``; returns ``nav`` (the simulator's own array, not a copy).

        ``u_cmd``: (5,) [rudder, elevon_left, elevon_right, flap] rad and
        throttle 0..1; in force-input mode (6,) body X, Y, Z (N), L, M, N (N m).
        """
        u = u_cmd
        if not (type(u) is np.ndarray and u.dtype == np.float64 and u.flags.c_contiguous):
            u = np.ascontiguousarray(u, dtype=float)  # one compiled signature
        if self._stick_armed and not self.force_input:
            self._apply_sticks()
        # the turbulence at the start of the step's state (fc holds the last nav
        # evaluation); the actuators and the engine do not touch it
        if self._turb is not None:
            if self._gust_ready:  # drawn at reset: the gust the aircraft starts in
                self._gust_ready = False
            else:
                self._gust[:] = self._turb.step(self._fc[FC_ALT], self._fc[FC_VT])
        # actuators' and engine's trajectories over the step (start, middle, end: the RK4
        # stage times; they depend on the held commands only), then RK4 with them moving
        m = sim_step(u, self._ws, self._ab, self.plant.params, self.plant.tab_f,
                     self.plant.tab_i, self._n,
                     self.quat, self.force_input, self.dt, self.t, self._idle)
        self.clamp_mask = int(m)
        if self.loads_hook is not None:
            self.loads_hook(self.t, self.stage_loads)
        self.t += self.dt
        return self.nav

    def run(self, u_cmd: np.ndarray, duration: float) -> np.ndarray:
        """Step with a constant command for ``duration`` s; returns the nav history."""
        n = int(round(duration / self.dt))
        out = np.empty((n + 1, N_NAV))
        out[0] = self.nav
        u = np.ascontiguousarray(u_cmd, dtype=float)
        for i in range(n):
            out[i + 1] = self.step(u)
        return out

    def equilibrium_forces(self) -> np.ndarray:
        """Force-input vector (X..N) that zeroes the accelerations at the current state.

        In force-input mode this is what holds the craft at a trim: minus the
        zero-surface aerodynamic loads and the weight, plus the ``omega x``
        terms of a steady turn.
        """
        x = self._x12
        xdot, _ = self.plant.derivatives(x, self._zero_surf, 0.0, None, self.wind_ned)
        m = self.plant.mp[MP_MASS]
        f = np.empty(6)
        f[:3] = -m * xdot[3:6]
        f[3:] = -self.plant.J @ xdot[9:12]
        return f


# --------------------------------------------------------------------------- scenarios


def _load_scenario(path: str | Path) -> dict:
    """Parse an open-loop scenario YAML (see config/scenarios/open_loop_elevon_step.yaml)."""
    from src_common.config import ConfigError, Section, load_yaml, resolve_config

    path = resolve_config(path, "scenarios")
    root = Section(load_yaml(path), path)
    if root.str("kind", "open-loop") != "open-loop":
        raise ConfigError(path, "kind", f"{root.str('kind')!r} scenario: 'python -m sim run' "
                          "flies open-loop ones; closed-loop ones fly with "
                          "'python -m flightsw scenario NAME'")
    sc: dict[str, Any] = {
        "path": str(path),
        "airframe": root.str("airframe", "default"),
        "dt": root.float("dt", 0.01, positive=True),
        "duration": root.float("duration_s", positive=True),
        "attitude": root.str("attitude", "euler", choices=("euler", "quaternion")),
        "actuators": root.str("actuators", "airframe",
                              choices=("airframe", "instant", "realistic")),
        "turbulence": root.str("turbulence", "none"),
        "seed": root.int("seed", 0),
        "wind_ned": root.vector("wind_ned_mps", 3, [0.0, 0.0, 0.0]),
        # None: the airframe config's own choice (sim.gravity.airframe_gravity)
        "gravity": (root.str("gravity", choices=GRAVITY_MODELS) if root.has("gravity")
                    else None),
        "factors": ModelFactors.from_mapping(root.data.get("factors") or {},
                                             f"{path} (factors)"),
    }
    ini = root.section("initial")
    tr: dict[str, float] = {"alt": ini.float("alt_m")}
    if ini.has("mach") == ini.has("tas_mps"):
        raise ConfigError(path, "initial", "give exactly one of 'mach' and 'tas_mps'")
    if ini.has("mach"):
        tr["mach"] = ini.float("mach", positive=True)
    else:
        tr["tas"] = ini.float("tas_mps", positive=True)
    tr["climb_rate"] = ini.float("climb_rate_mps", 0.0)
    tr["turn_rate"] = math.radians(ini.float("turn_rate_deg_s", 0.0))
    sc["trim"] = tr
    rows = root.data.get("commands", [])
    if not isinstance(rows, list):
        raise ConfigError(path, "commands", "expected a list of {t: ..., channel: value}")
    keys = {"rudder_deg": 0, "elevon_left_deg": 1, "elevon_right_deg": 2, "flap_deg": 3,
            "throttle": 4, "elevon_deg": -1, "elevon_diff_deg": -2}
    table = []
    last_t = -math.inf
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise ConfigError(path, f"commands[{i}]", "expected a mapping")
        sec = Section(row, path, f"commands[{i}]")
        t = sec.float("t", min=0.0)
        if t < last_t:
            raise ConfigError(path, f"commands[{i}].t", "times must not decrease")
        last_t = t
        chans = {}
        for k in row:
            if k == "t":
                continue
            if k not in keys:
                raise ConfigError(path, f"commands[{i}].{k}",
                                  f"unknown channel; use one of {sorted(keys)}")
            chans[k] = sec.float(k)
        table.append((t, chans))
    sc["commands"] = table
    return sc


def _command_schedule(sc: dict, u_trim: np.ndarray, n: int, dt: float) -> np.ndarray:
    """Per-step command array (n, 5): trim values overridden by the time table.

    A row holds from its time until the next row; channels a row does not name
    keep their previous value (the trim's before the first row).
    """
    u = np.tile(u_trim, (n, 1))
    cur = u_trim.copy()
    d = math.pi / 180.0
    rows = sc["commands"]
    times = [r[0] for r in rows] + [math.inf]
    for j, (t0, chans) in enumerate(rows):
        for k, v in chans.items():
            if k == "rudder_deg":
                cur[0] = v * d
            elif k == "elevon_left_deg":
                cur[1] = v * d
            elif k == "elevon_right_deg":
                cur[2] = v * d
            elif k == "flap_deg":
                cur[3] = v * d
            elif k == "throttle":
                cur[4] = v
            elif k == "elevon_deg":  # symmetric: both elevons
                cur[1] = cur[2] = v * d
        if "elevon_diff_deg" in chans:  # differential about the current symmetric
            ds = 0.5 * (cur[1] + cur[2])
            cur[1] = ds + 0.5 * chans["elevon_diff_deg"] * d
            cur[2] = ds - 0.5 * chans["elevon_diff_deg"] * d
        i0 = int(math.ceil(t0 / dt - 1e-9))
        i1 = min(n, int(math.ceil(times[j + 1] / dt - 1e-9)) if times[j + 1] < math.inf else n)
        if i0 < n:
            u[i0:i1] = cur
    return u


def run_scenario(path: str | Path) -> tuple[np.ndarray, dict]:
    """Fly an open-loop scenario; returns the nav history (n+1, N_NAV) and info."""
    from sim.trim import trim

    sc = _load_scenario(path)
    mode = None if sc["actuators"] == "airframe" else sc["actuators"]
    sim = Simulator(sc["airframe"], dt=sc["dt"], turbulence=sc["turbulence"], seed=sc["seed"],
                    wind_ned=sc["wind_ned"], attitude=sc["attitude"], actuator_mode=mode,
                    gravity=sc["gravity"], factors=sc["factors"])
    tr = trim(sim, **sc["trim"])
    C = np.empty((3, 3))
    x0 = tr.x0.copy()
    eom.dcm_from_euler(x0[6], x0[7], x0[8], C)
    x0[3:6] += C.T @ sim.wind_ned
    sim.reset(x0, tr.u0, tr.thrust)
    n = int(round(sc["duration"] / sim.dt))
    u = _command_schedule(sc, tr.u0, n, sim.dt)
    out = np.empty((n + 1, N_NAV))
    out[0] = sim.nav
    for i in range(n):
        out[i + 1] = sim.step(u[i])
    return out, {"scenario": sc, "trim": tr}


def write_history(hist: np.ndarray, path: str | Path) -> None:
    """Write a nav history as CSV (header = NAV_NAMES) or npz (one array per name)."""
    path = Path(path)
    if path.suffix == ".npz":
        np.savez(path, **{n: hist[:, i] for i, n in enumerate(NAV_NAMES)})
    else:
        np.savetxt(path, hist, delimiter=",", header=",".join(NAV_NAMES), comments="",
                   fmt="%.9g")


def plot_history(hist: np.ndarray, out_dir: str | Path, title: str = "") -> list[Path]:
    """Time-history plots (matplotlib, optional): attitude/rates, air data, controls."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = hist[:, NAV_T]
    d = 180.0 / math.pi
    x = hist[:, NAV_X]
    panels = [
        ("attitude", [("phi", x[:, 6] * d), ("theta", x[:, 7] * d), ("psi", x[:, 8] * d)],
         "deg"),
        ("rates", [("P", x[:, 9] * d), ("Q", x[:, 10] * d), ("R", x[:, 11] * d)], "deg/s"),
        ("air_data", [("alpha", hist[:, NAV_ALPHA] * d), ("beta", hist[:, NAV_BETA] * d)],
         "deg"),
        ("speed_alt", [("airspeed m/s", hist[:, NAV_VT]), ("alt - alt0 m",
                                                            hist[:, NAV_ALT] - hist[0, NAV_ALT])],
         ""),
        ("surfaces", [(n, hist[:, NAV_ACT][:, i] * d) for i, n in
                      enumerate(("rudder", "elevon L", "elevon R"))], "deg"),
        ("thrust", [("thrust N", hist[:, NAV_THRUST])], "N"),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.2 * len(panels)), sharex=True)
    for ax, (name, series, unit) in zip(axes, panels, strict=True):
        for lab, y in series:
            ax.plot(t, y, label=lab)
        ax.set_ylabel(unit or name)
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    p = out_dir / "history.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return [p]


def main_run(argv: list[str] | None = None) -> int:
    """``python -m sim run SCENARIO.yaml [--out FILE.csv|.npz] [--plot DIR]``."""
    ap = argparse.ArgumentParser(prog="python -m sim run",
                                 description="Fly an open-loop scenario from a trim.")
    ap.add_argument("scenario", help="scenario YAML (or a name under config/scenarios)")
    ap.add_argument("--out", help="time history, .csv or .npz")
    ap.add_argument("--plot", metavar="DIR", help="write plots (needs matplotlib)")
    a = ap.parse_args(argv)
    hist, info = run_scenario(a.scenario)
    tr = info["trim"]
    d = 180.0 / math.pi
    print(f"trim: alpha {tr.alpha * d:.3f} deg, theta {tr.theta * d:.3f} deg, "
          f"elevons {tr.elevon_left * d:.3f}/{tr.elevon_right * d:.3f} deg, "
          f"thrust {tr.thrust:.1f} N")
    last = hist[-1]
    print(f"t = {last[NAV_T]:.2f} s: alpha {last[NAV_ALPHA] * d:.2f} deg, "
          f"theta {last[1 + 7] * d:.2f} deg, Q {last[1 + 10] * d:.2f} deg/s, "
          f"alt {last[NAV_ALT]:.1f} m, V {last[NAV_VT]:.1f} m/s")
    if a.out:
        write_history(hist, a.out)
        print(f"wrote {a.out}")
    if a.plot:
        try:
            files = plot_history(hist, a.plot, title=Path(a.scenario).stem)
        except ImportError:
            print("matplotlib not installed: no plots", file=sys.stderr)
        else:
            print("wrote " + ", ".join(str(f) for f in files))
    return 0
