"""Gain schedule over altitude and Mach, precomputed and interpolated per tick.

The thesis re-linearised the airframe and re-solved the Riccati equation
every 0.4 s in flight (5.8). Here the same design is done once, offline, on a
grid of level-flight trims; per tick the gains, the trim state and the trim
inputs are interpolated bilinearly between the four surrounding grid points
(continuous in altitude and Mach; the tests check that neighbouring gains
differ little). An online re-solve is available separately
(:mod:`flightsw.control.resolve`) for flight away from the grid's trims.

This module holds only the data and its lookup and storage (numpy, no
simulator, no numba); the design is :mod:`flightsw.control.design`, and the
built file with its provenance :mod:`flightsw.control.artifact`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

ARCHS = ("thesis-force", "thesis-pinv", "lq-alloc")

#: rows of ``tau_trim``, ``B_act`` and ``D_flap``: body forces and moments
AXES = ("X", "Y", "Z", "L", "M", "N")
#: columns of ``B_act`` (the actuator design model's inputs, in this order);
#: ``u_trim`` is in the contract order of all five (``src_common.state.ACT_NAMES``)
B_ACT_INPUTS = ("rudder", "elevon_left", "elevon_right", "throttle")

# The design (trims, linearisation, LQ) lives in flightsw.control.design and
# needs the simulator and numba; this module must not, so that the flight
# software can load and fly a built schedule without them. The old names stay
# importable from here, resolved on first use.
_DESIGN_NAMES = frozenset({
    "build_schedule", "design_point", "design_trim", "gust_model", "flap_load_curve",
    "trim_control_forces", "FLAP_CURVE_DEG", "Progress", "_stability_margin", "_aero_cache",
})


def __getattr__(name: str) -> Any:
    if name in _DESIGN_NAMES:
        from flightsw.control import design

        return getattr(design, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class GainSchedule:
    """Gains and trims on an (altitude, Mach) grid.

    ``K[i, j]`` is the gain at ``alts[i]``, ``machs[j]``; ``x_trim`` (12,),
    ``u_trim`` (5: rudder, eL, eR, flap, throttle), ``tau_trim`` (6: the body
    forces and moments the controls and engine supply at trim), ``B_act``
    (6x4, SI; rows :data:`AXES`, columns :data:`B_ACT_INPUTS`), ``D_flap``
    (``flap_grid`` x 6: the loads the flap adds at each deflection of
    ``flap_grid`` (rad) over flap zero, at the trim state: its real,
    nonlinear effect, for an allocation that uses it as a secondary pitch
    effector) and the trim airspeed.
    """

    arch: str
    alts: np.ndarray
    machs: np.ndarray
    K: np.ndarray
    x_trim: np.ndarray
    u_trim: np.ndarray
    tau_trim: np.ndarray
    B_act: np.ndarray
    vt: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    integrators: tuple[str, ...]
    max_cl_real: np.ndarray = field(default_factory=lambda: np.zeros(0))
    meta: dict = field(default_factory=dict)
    flap_grid: np.ndarray = field(default_factory=lambda: np.zeros(0))
    D_flap: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _scratch: dict = field(default_factory=dict, repr=False, compare=False)

    # ------------------------------------------------------------------ lookup
    def _weights(self, alt: float, mach: float):
        i, fa = _bracket(self.alts, alt)
        j, fm = _bracket(self.machs, mach)
        return i, j, fa, fm

    def lookup(self, alt: float, mach: float, K_out, x_out, u_out, tau_out, bact_out) -> None:
        """Bilinear interpolation of every scheduled quantity into the outputs.

        Per tick: the products go through scratch arrays kept per shape, so
        nothing is allocated after the first call.
        """
        i, j, fa, fm = self._weights(alt, mach)
        for arr, out in ((self.K, K_out), (self.x_trim, x_out), (self.u_trim, u_out),
                         (self.tau_trim, tau_out), (self.B_act, bact_out)):
            self._blend(arr, i, j, fa, fm, out)

    def lookup_flap_curve(self, alt: float, mach: float, out: np.ndarray) -> None:
        """Bilinear interpolation of the flap's load curve ``D_flap`` (nf, 6) into ``out``."""
        i, j, fa, fm = self._weights(alt, mach)
        self._blend(self.D_flap, i, j, fa, fm, out)

    def _blend(self, arr: np.ndarray, i: int, j: int, fa: float, fm: float,
               out: np.ndarray) -> None:
        tmp = self._scratch.get(out.shape)
        if tmp is None:
            tmp = self._scratch[out.shape] = np.empty(out.shape)
        # a grid of one value in a direction: its neighbour is itself (weight 0)
        i1 = i + 1 if i + 1 < arr.shape[0] else i
        j1 = j + 1 if j + 1 < arr.shape[1] else j
        np.multiply(arr[i, j], (1 - fa) * (1 - fm), out=out)
        np.multiply(arr[i, j1], (1 - fa) * fm, out=tmp)
        out += tmp
        np.multiply(arr[i1, j], fa * (1 - fm), out=tmp)
        out += tmp
        np.multiply(arr[i1, j1], fa * fm, out=tmp)
        out += tmp

    # ------------------------------------------------------------------ storage
    def arrays(self) -> dict[str, np.ndarray]:
        """Every field as an array, as :meth:`save` writes them (numbers and strings only)."""
        return dict(
            arch=np.array(self.arch), alts=self.alts, machs=self.machs, K=self.K,
            x_trim=self.x_trim, u_trim=self.u_trim, tau_trim=self.tau_trim,
            B_act=self.B_act, vt=self.vt, states=np.array(self.states, dtype=str),
            inputs=np.array(self.inputs, dtype=str),
            integrators=np.array(self.integrators, dtype=str),
            max_cl_real=self.max_cl_real, meta=np.array(json.dumps(self.meta)),
            flap_grid=self.flap_grid, D_flap=self.D_flap,
        )

    def save(self, path: str | Path | IO[bytes], **extra: np.ndarray) -> None:
        """Write an ``.npz`` (``extra``: further arrays stored beside the fields)."""
        np.savez_compressed(path, **self.arrays(), **extra)

    @classmethod
    def from_arrays(cls, z: Any) -> GainSchedule:
        """From a mapping of arrays as :meth:`arrays` gives (an open ``np.load``)."""
        files = set(z.files) if hasattr(z, "files") else set(z)
        return cls(
            arch=str(z["arch"]), alts=z["alts"], machs=z["machs"], K=z["K"],
            x_trim=z["x_trim"], u_trim=z["u_trim"], tau_trim=z["tau_trim"],
            B_act=z["B_act"], vt=z["vt"], states=tuple(str(s) for s in z["states"]),
            inputs=tuple(str(s) for s in z["inputs"]),
            integrators=tuple(str(s) for s in z["integrators"]),
            max_cl_real=z["max_cl_real"], meta=json.loads(str(z["meta"])),
            flap_grid=z["flap_grid"] if "flap_grid" in files else np.zeros(0),
            D_flap=z["D_flap"] if "D_flap" in files else np.zeros(0),
        )

    @classmethod
    def load(cls, path: str | Path) -> GainSchedule:
        with np.load(path, allow_pickle=False) as z:
            return cls.from_arrays(z)


def _bracket(grid: np.ndarray, x: float) -> tuple[int, float]:
    n = grid.shape[0]
    if n == 1:
        return 0, 0.0
    if x <= grid[0]:
        return 0, 0.0
    if x >= grid[-1]:
        return n - 2, 1.0
    i = int(np.searchsorted(grid, x) - 1)
    return i, float((x - grid[i]) / (grid[i + 1] - grid[i]))
