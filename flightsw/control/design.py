"""Design of the gain schedule: trim, linearise and solve the LQ problem per grid point.

The offline half of :mod:`flightsw.control.schedule`: everything here needs the
simulator (``sim``: trims, linearisation, aero loads) and so numba. The data
class the flight software flies with, :class:`~flightsw.control.schedule.GainSchedule`,
stays in ``schedule.py`` and imports neither; the built schedule reaches the
aircraft as a file (:mod:`flightsw.control.artifact`, ``docs/schedule.md``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flightsw.control.lq import (
    actuator_design_model,
    bryson,
    closed_loop_eigenvalues,
    force_design_model,
    lqr,
)
from flightsw.control.schedule import ARCHS, GainSchedule
from flightsw.control.weights import DesignWeights

#: ``progress(done, total, alt_m, mach, max_cl_real)`` after each design point
Progress = Callable[[int, int, float, float, float], None]


def design_trim(airframe, weights: DesignWeights, alt: float, mach: float):
    """The level trim a design point is built around.

    Flap at zero (the thesis, 5.2), or with ``weights.flap_trim_elevon`` the
    split flap as a pitch trim: the flap deflection (within ``0..flap_max``)
    whose level trim puts the symmetric elevon at that angle. The elevon then
    sits where its moment curve is linear with the same authority nose-up and
    nose-down (DATCOM's curve flattens above about 15 deg, so with the flap at
    zero and the elevon trimmed near 9 deg little nose-down authority is left);
    the flap's own large nose-down moment carries the trim.
    """
    from scipy.optimize import brentq

    from sim.trim import trim, trim_level

    target = weights.flap_trim_elevon
    tr0 = trim_level(airframe, alt, mach=mach)
    if target is None or tr0.elevon_sym <= target:
        return tr0
    fmax = airframe.actuators.flap_max_rad

    def excess(f: float) -> float:
        return trim(airframe, alt, mach=mach, flap=f).elevon_sym - target

    if excess(fmax) > 0:
        return trim(airframe, alt, mach=mach, flap=fmax)
    f = brentq(excess, 0.0, fmax, xtol=1e-7)
    return trim(airframe, alt, mach=mach, flap=f)


def design_point(airframe, arch: str, weights: DesignWeights, alt: float, mach: float,
                 dt: float | None = None, actuators: str = "realistic"):
    """Trim, linearise and solve the LQ problem at one flight condition.

    Returns ``(K, trim, lin, model)``.
    """
    from sim.linearize import linearize

    trim = design_trim(airframe, weights, alt, mach)
    lin = linearize(airframe, trim)
    with_act = arch == "lq-alloc" and actuators == "realistic"
    if arch == "lq-alloc":
        act = airframe.actuators
        gust_E = gust_tau = None
        if weights.disturbance == "dryden":
            gust_E, gust_tau = gust_model(airframe, trim)
        model = actuator_design_model(
            lin, airframe.engine.time_constant_s, weights.integrators,
            act.natural_frequency_rad_s if with_act else None, act.damping, gust_E, gust_tau)
    else:
        model = force_design_model(lin, weights.integrators)
    Q = bryson(weights.state_max_for(with_act))
    R = bryson(weights.input_max)
    if Q.shape[0] != model.A.shape[0]:
        raise ValueError(
            f"weights '{weights.name}': {Q.shape[0]} state maxima for a "
            f"{model.A.shape[0]}-state design model ({', '.join(model.states)})"
        )
    if R.shape[0] != model.B.shape[1]:
        raise ValueError(
            f"weights '{weights.name}': {R.shape[0]} input maxima for "
            f"{model.B.shape[1]} inputs ({', '.join(model.inputs)})"
        )
    R_rate = None if weights.command_rate_max is None else bryson(weights.command_rate_max)
    K = lqr(model.A, model.B, Q, R, dt, R_rate)
    return K, trim, lin, model


# gust perturbation for the central differences of E, m/s (the loads are smooth in it)
_H_GUST = 1e-3


def gust_model(airframe, trim) -> tuple[np.ndarray, np.ndarray]:
    """The turbulence as a disturbance of the linear model at a trim.

    ``E`` (12x3): ``d xdot / d gust_b`` of the full model (central differences
    on the simulator's kernels, as the linearisation), and the Markov time
    constants ``L / V`` (s) of the MIL-F-8785C scale lengths at the trim
    altitude (u, v, w; the scale lengths do not depend on the intensity).
    """
    from sim.model import plant_of
    from sim.turbulence import dryden_params, level_tables

    plant = plant_of(airframe)
    x0 = np.asarray(trim.x0, float)
    surf = np.asarray(trim.u0[:4], float)
    cols = []
    for j in range(3):
        g = np.zeros(3)
        g[j] = _H_GUST
        fp = plant.derivatives(x0, surf, trim.thrust, gust_b=g)[0]
        fm = plant.derivatives(x0, surf, trim.thrust, gust_b=-g)[0]
        cols.append((fp - fm) / (2.0 * _H_GUST))
    E = np.column_stack(cols)
    w20, poe_alt, poe_sig = level_tables("moderate")
    sigma, L = np.zeros(3), np.zeros(3)
    dryden_params(float(trim.alt), w20, poe_alt, poe_sig, sigma, L)
    return E, L / float(trim.tas)


#: flap deflections of the scheduled flap load curve, deg (the DATCOM deck has
#: 1 2 5 10 ... 40; one degree resolves the model's interpolant between them)
FLAP_CURVE_DEG = np.arange(0.0, 41.0, 1.0)


def flap_load_curve(airframe, trim, grid_deg: np.ndarray = FLAP_CURVE_DEG) -> np.ndarray:
    """Loads (X Y Z L M N) the flap adds at each deflection of ``grid_deg`` over flap 0.

    At the trim state (its alpha, airspeed, elevons and thrust), from the
    simulator's loads: the flap's real effect, which flattens from about
    -0.006 dCM per degree near zero to about -0.0023 above 15 deg.
    """
    from sim.model import plant_of

    plant = plant_of(airframe)
    x0 = np.asarray(trim.x0, float)
    surf = np.asarray(trim.u0[:4], float).copy()
    rows = []
    for f in np.asarray(grid_deg, float) * (np.pi / 180.0):
        surf[3] = f
        rows.append(np.asarray(plant.loads(x0, surf, trim.thrust)[0], float))
    rows = np.array(rows)
    return rows - rows[0]


def trim_control_forces(airframe, trim) -> np.ndarray:
    """Body forces and moments the surfaces and engine supply at a trim point.

    What the force-input airframe (thesis Figure 5.5) must be given to hold
    the trim: total aero minus aero with every surface at zero, plus thrust.
    """
    aero = _aero_cache(airframe)
    args = (trim.alpha, trim.beta, trim.tas, trim.mach, trim.alt)
    f_on, _ = aero.forces_moments(*args, trim.u0[:4], 0.0, 0.0, 0.0, trim.qbar)
    f_off, _ = aero.forces_moments(*args, np.zeros(4), 0.0, 0.0, 0.0, trim.qbar)
    tau = f_on - f_off
    tau[0] += trim.thrust
    tau[4] += trim.thrust * airframe.engine.thrust_offset_z_m
    return tau


_AERO = {}


def _aero_cache(airframe):
    from sim.aero.buildup import AeroModel

    key = airframe.source
    if key not in _AERO:
        _AERO[key] = AeroModel.load(airframe)
    return _AERO[key]


def _stability_margin(model, K, dt):
    """Largest closed-loop real part (continuous) or log|z|/dt (discrete): < 0 is stable."""
    if dt is None:
        return float(np.max(closed_loop_eigenvalues(model, K).real))
    from flightsw.control.lq import discrete_closed_loop

    z = np.linalg.eigvals(discrete_closed_loop(model, K, dt))
    return float(np.max(np.log(np.abs(z))) / dt)


def build_schedule(airframe, arch: str, weights: DesignWeights, alts, machs,
                   dt: float | None = None, actuators: str = "realistic",
                   progress: Progress | None = None) -> GainSchedule:
    """Design the controller at every grid point (offline).

    ``progress``, if given, is called after each point (a build of a 3 x 3
    grid takes tens of seconds).
    """
    from flightsw.control.lq import actuator_effectiveness

    if arch not in ARCHS:
        raise ValueError(f"unknown architecture {arch!r}; choose from {ARCHS}")
    alts = np.asarray(alts, float)
    machs = np.asarray(machs, float)
    Ks, xs, us, taus, bs, vts, cl, df = [], [], [], [], [], [], [], []
    model = None
    for alt in alts:
        rowK, rowx, rowu, rowt, rowb, rowv, rowc, rowd = ([] for _ in range(8))
        for mach in machs:
            K, trim, lin, model = design_point(airframe, arch, weights, float(alt),
                                               float(mach), dt, actuators)
            rowK.append(K)
            rowx.append(np.asarray(trim.x0, float))
            rowu.append(np.asarray(trim.u0, float))
            rowt.append(trim_control_forces(airframe, trim))
            rowb.append(actuator_effectiveness(lin))
            rowv.append(trim.tas)
            rowc.append(_stability_margin(model, K, dt))
            rowd.append(flap_load_curve(airframe, trim))
            if progress is not None:
                progress(len(Ks) * len(machs) + len(rowc), len(alts) * len(machs),
                         float(alt), float(mach), rowc[-1])
        Ks.append(rowK)
        xs.append(rowx)
        us.append(rowu)
        taus.append(rowt)
        bs.append(rowb)
        vts.append(rowv)
        cl.append(rowc)
        df.append(rowd)
    states = model.states
    if weights.command_rate_max is not None:
        states = states + tuple(f"cmd_{n}" for n in model.inputs)
    return GainSchedule(
        arch=arch, alts=alts, machs=machs, K=np.array(Ks), x_trim=np.array(xs),
        u_trim=np.array(us), tau_trim=np.array(taus), B_act=np.array(bs), vt=np.array(vts),
        states=states, inputs=model.inputs, integrators=tuple(weights.integrators),
        max_cl_real=np.array(cl),
        meta={"airframe": airframe.name, "weights": weights.name, "dt": dt,
              "actuators": actuators},
        flap_grid=FLAP_CURVE_DEG * (np.pi / 180.0), D_flap=np.array(df),
    )
