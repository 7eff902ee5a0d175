"""Numerical linearisation of the full model about a trim (thesis 5.3-5.6).

Everything is differentiated by central differences on the very kernels the
simulator integrates (:class:`sim.model.Plant`), in the thesis' state order:

- ``A`` (12x12): ``d xdot / d x`` with surfaces and thrust held at the trim
  (the thesis' linearisation target, Figures 5.4/5.5, holds its inputs too);
- ``B_forces`` (12x6): ``d xdot / d (X, Y, Z, L, M, N)``, body forces and
  moments added at the c.g. (5.4.2); analytically ``1/m`` on U, V, W and
  ``J^-1`` on P, Q, R;
- ``B_actuators`` (6x4): ``d (X, Y, Z, L, M, N) / d (rudder, elevon_left,
  elevon_right, throttle)`` of the aerodynamic plus engine loads, per DEGREE
  of surface and per unit throttle (steady thrust, the engine lag left out as
  in the thesis' variable-gain engine), thesis (5.13);
- eigenvalues of ``A``, with each mode named from its eigenvector.

The composite control matrix ``B_controls = B_forces @ B_actuators`` (12x4,
per degree / per unit) is what an actuator-input controller designs with.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.model import Plant, plant_of
from sim.trim import TrimResult, trim
from src_common.state import N_STATE, STATE_NAMES

FORCE_NAMES = ("X", "Y", "Z", "L", "M", "N")
ACTUATOR_INPUT_NAMES = ("rudder_deg", "elevon_left_deg", "elevon_right_deg", "throttle")
_DEG = math.pi / 180.0

# perturbation per state: positions m, velocities m/s, angles rad, rates rad/s.
# Small against the table spacings (the interpolant is C1 cubic, so central
# differences are second-order accurate inside a cell) and large against
# rounding (derivatives ~10, eps ~1e-16).
_H_STATE = np.array([0.5, 0.5, 0.5, 1e-3, 1e-3, 1e-3, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5])
_H_FORCE = 1.0  # N, N m: the response is exactly linear
_H_SURF_DEG = 0.01
_H_THRUST = 1.0  # N

# states that make a mode longitudinal or lateral (positions excluded)
_LON = (5, 3, 7, 10)  # W, U, theta, Q  (Ze separately: the height mode)
_LAT = (4, 6, 8, 9, 11)  # V, phi, psi, P, R


@dataclass
class Linearization:
    """Linear model about a trim; see the module docstring for the matrices."""

    A: np.ndarray
    B_forces: np.ndarray
    B_actuators: np.ndarray
    eigenvalues: np.ndarray
    trim: TrimResult
    eigenvectors: np.ndarray | None = None

    @property
    def B_controls(self) -> np.ndarray:
        """``d xdot / d (rudder deg, elevon_left deg, elevon_right deg, throttle)`` (12x4)."""
        return self.B_forces @ self.B_actuators

    def modes(self) -> list[dict[str, Any]]:
        """The eigenvalues with a mode name, frequency, damping and doubling/halving time."""
        return classify_modes(self.eigenvalues, self.eigenvectors, self.trim.tas)

    def to_dict(self) -> dict[str, Any]:
        d = 180.0 / math.pi
        t = self.trim
        return {
            "trim": {
                "alt_m": t.alt, "tas_mps": t.tas, "mach": t.mach,
                "alpha_deg": t.alpha * d, "theta_deg": t.theta * d, "phi_deg": t.phi * d,
                "elevon_left_deg": t.elevon_left * d, "elevon_right_deg": t.elevon_right * d,
                "rudder_deg": t.rudder * d, "thrust_N": t.thrust, "throttle": t.throttle,
                "climb_rate_mps": t.climb_rate, "turn_rate_deg_s": t.turn_rate * d,
                "success": t.success, "notes": t.notes,
            },
            "state_names": list(STATE_NAMES),
            "A": self.A.tolist(),
            "B_forces": self.B_forces.tolist(),
            "B_forces_inputs": list(FORCE_NAMES),
            "B_actuators": self.B_actuators.tolist(),
            "B_actuators_rows": list(FORCE_NAMES),
            "B_actuators_columns": list(ACTUATOR_INPUT_NAMES),
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues],
            "modes": [{k: v for k, v in m.items() if k != "eigenvalue"}
                      | {"eigenvalue": [m["eigenvalue"].real, m["eigenvalue"].imag]}
                      for m in self.modes()],
        }


def classify_modes(eig: np.ndarray, vec: np.ndarray | None, V: float) -> list[dict[str, Any]]:
    """Name each eigenvalue from the states its eigenvector moves.

    Velocities are scaled by the airspeed (so they compare with angles) and
    positions by 1000 m. A mode is longitudinal when U, W, theta, Q (and Ze) carry
    most of its scaled eigenvector, lateral when V, phi, psi, P, R do. Names:
    short period (the fast longitudinal roots, oscillatory or split into two
    real ones), phugoid / height (slow longitudinal), Dutch roll (oscillatory
    lateral), roll (fast real lateral), spiral (slow real lateral), neutral
    (zero: Xn, Ye and psi do not feed back).
    """
    out = []
    scale = np.ones(N_STATE)
    scale[3:6] = 1.0 / V
    scale[0:3] = 1.0 / 1000.0
    for i, lam in enumerate(eig):
        mag = abs(lam)
        info: dict[str, Any] = {"eigenvalue": complex(lam)}
        if vec is not None:
            v = np.abs(vec[:, i]) * scale
            dominant = STATE_NAMES[int(np.argmax(v))]
            lon = float(np.sum(v[list(_LON)] ** 2) + v[2] ** 2)
            lat = float(np.sum(v[list(_LAT)] ** 2))
            kind = "lon" if lon >= lat else "lat"
            if mag < 1e-7:  # neutral: the eigenvector is a pure position or heading
                kind = "lat" if v[1] + v[8] > v[0] else "lon"

        else:
            kind, dominant = "?", "?"
        osc = abs(lam.imag) > 1e-9 * max(1.0, mag)
        if mag < 1e-7:
            name = "neutral"
        elif kind == "lon":
            if mag > 1.0:
                name = "short period"
            elif osc:
                name = "phugoid"
            else:
                name = "phugoid/height (real)"
        else:
            if osc:
                name = "Dutch roll"
            elif mag > 0.1:
                name = "roll"
            else:
                name = "spiral"
        info["mode"] = name
        info["axis"] = kind
        info["dominant_state"] = dominant
        info["wn_rad_s"] = float(mag)
        info["zeta"] = float(-lam.real / mag) if mag > 0 else 0.0
        if lam.real > 1e-12:
            info["time_to_double_s"] = float(math.log(2.0) / lam.real)
        elif lam.real < -1e-12:
            info["time_to_half_s"] = float(math.log(2.0) / -lam.real)
        out.append(info)
    return out


def _central(f, x0: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Jacobian of ``f`` at ``x0`` by central differences, columns per input."""
    cols = []
    for j in range(x0.size):
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += h[j]
        xm[j] -= h[j]
        cols.append((f(xp) - f(xm)) / (2.0 * h[j]))
    return np.column_stack(cols)


def jacobians(plant: Plant, x0: np.ndarray, surf0: np.ndarray, thrust0: float,
              alt: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B_forces, B_actuators)`` at any point, equilibrium or not.

    The thesis linearised its force-input target at (5.12), "very close to an
    equilibrium point", with the surfaces at zero; this reproduces that
    (``surf0 = 0``) as well as linearisations about a true trim.
    """
    x0 = np.asarray(x0, dtype=float)
    surf0 = np.asarray(surf0, dtype=float)
    T0 = float(thrust0)
    A = _central(lambda x: plant.derivatives(x, surf0, T0)[0], x0, _H_STATE)
    B_forces = _central(lambda e: plant.derivatives(x0, surf0, T0, e)[0], np.zeros(6),
                        np.full(6, _H_FORCE))

    def loads_of(v: np.ndarray) -> np.ndarray:
        s = surf0.copy()
        s[0:3] += v[0:3] * _DEG
        return plant.loads(x0, s, T0 + v[3])[0]

    h = np.array([_H_SURF_DEG, _H_SURF_DEG, _H_SURF_DEG, _H_THRUST])
    Bu = _central(loads_of, np.zeros(4), h)
    # thrust column -> per unit throttle (steady thrust of the engine at this altitude)
    Bu[:, 3] *= plant.max_thrust(-x0[2] if alt is None else alt)
    return A, B_forces, Bu


def _sorted_eig(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    eig, vec = np.linalg.eig(A)
    order = np.lexsort((eig.imag, eig.real))
    return eig[order], vec[:, order]


def linearize(airframe_or_sim: Any, trim_result: TrimResult | None = None) -> Linearization:
    """Linearise the full nonlinear model about a trim.

    Parameters
    ----------
    airframe_or_sim : Simulator, Plant, Airframe or airframe name/path.
    trim_result : the operating point; default a level trim at 5000 m, 140 m/s
        (thesis (5.12)).
    """
    plant: Plant = plant_of(airframe_or_sim)
    tr = trim_result if trim_result is not None else trim(plant, alt=5000.0, tas=140.0)
    A, Bf, Bu = jacobians(plant, tr.x0, tr.u0[:4], tr.thrust, tr.alt)
    eig, vec = _sorted_eig(A)
    return Linearization(A=A, B_forces=Bf, B_actuators=Bu, eigenvalues=eig, trim=tr,
                         eigenvectors=vec)


# --------------------------------------------------------------------------- CLI


def main_linearize(argv: list[str] | None = None) -> int:
    """``python -m sim linearize --alt M (--mach M | --tas MPS) [--airframe F] [--json]``."""
    ap = argparse.ArgumentParser(prog="python -m sim linearize",
                                 description="Trim the full model and linearise about it.")
    ap.add_argument("--alt", type=float, required=True, help="altitude, m")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--mach", type=float, help="Mach number")
    g.add_argument("--tas", type=float, help="true airspeed, m/s")
    ap.add_argument("--climb-rate", type=float, default=0.0, help="m/s (negative: descent)")
    ap.add_argument("--turn-rate", type=float, default=0.0, help="heading rate, deg/s")
    ap.add_argument("--airframe", default="default", help="airframe YAML or name")
    ap.add_argument("--json", action="store_true", help="print JSON")
    a = ap.parse_args(argv)
    plant = plant_of(a.airframe)
    tr = trim(plant, a.alt, tas=a.tas, mach=a.mach, climb_rate=a.climb_rate,
              turn_rate=math.radians(a.turn_rate))
    lin = linearize(plant, tr)
    if a.json:
        print(json.dumps(lin.to_dict(), indent=1))
        return 0 if tr.success else 1
    d = lin.to_dict()["trim"]
    print(f"{plant.airframe.name}: trim at {tr.alt:g} m, {tr.tas:.2f} m/s (Mach {tr.mach:.3f})"
          f"{'' if tr.success else '  NOT CONVERGED: ' + tr.message}")
    print(f"  alpha {d['alpha_deg']:.3f} deg  theta {d['theta_deg']:.3f} deg  "
          f"phi {d['phi_deg']:.3f} deg")
    print(f"  elevons L {d['elevon_left_deg']:.3f} R {d['elevon_right_deg']:.3f} deg  "
          f"rudder {d['rudder_deg']:.3f} deg  thrust {tr.thrust:.1f} N  "
          f"throttle {tr.throttle:.3f}")
    for n in tr.notes:
        print(f"  note: {n}")
    print("eigenvalues:")
    for m in lin.modes():
        lam = m["eigenvalue"]
        extra = ""
        if "time_to_double_s" in m:
            extra = f"  doubles in {m['time_to_double_s']:.3g} s"
        elif "time_to_half_s" in m:
            extra = f"  halves in {m['time_to_half_s']:.3g} s"
        print(f"  {lam.real:+11.5f} {lam.imag:+10.5f}i  {m['mode']:22s} ({m['axis']}, "
              f"{m['dominant_state']}){extra}")
    print("control effectiveness (per deg, per unit throttle):")
    print("       " + " ".join(f"{c:>16s}" for c in ACTUATOR_INPUT_NAMES))
    for i, r in enumerate(FORCE_NAMES):
        print(f"  {r:4s} " + " ".join(f"{v:16.4f}" for v in lin.B_actuators[i]))
    return 0 if tr.success else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_linearize())
