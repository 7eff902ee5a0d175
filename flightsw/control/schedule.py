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
from bisect import bisect_left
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
        c = self._scratch.get("grid")
        if c is None or c[0] is not self.alts or c[1] is not self.machs:
            c = self._scratch["grid"] = [self.alts, self.machs, self.alts.tolist(),
                                         self.machs.tolist(), (None, None, None)]
        else:
            last = c[4]  # one object, replaced whole: (alt, mach, weights)
            if alt == last[0] and mach == last[1]:
                return last[2]  # the same condition as the last lookup (the flap curve's)
        i, fa = _bracket_list(c[2], self.alts, alt)
        j, fm = _bracket_list(c[3], self.machs, mach)
        w = (i, j, fa, fm)
        c[4] = (alt, mach, w)
        return w

    def _packed(self) -> tuple:
        """Every scheduled quantity of a grid point in one row (made once, checked
        against the arrays' identity): ``(P (na, nm, L), views of the blended row
        shaped as each quantity, the row, a scratch row)``."""
        c = self._scratch.get("packed")
        if c is not None:
            s = c[0]
            if (s[0] is self.K and s[1] is self.x_trim and s[2] is self.u_trim
                    and s[3] is self.tau_trim and s[4] is self.B_act):
                return c[1]
        srcs = (self.K, self.x_trim, self.u_trim, self.tau_trim, self.B_act)
        na, nm = self.K.shape[:2]
        spans, o = [], 0
        for a in srcs:
            w = int(np.prod(a.shape[2:], dtype=np.int64))
            spans.append((o, o + w))
            o += w
        P = np.empty((na, nm, o))
        for a, (lo, hi) in zip(srcs, spans, strict=True):
            P[:, :, lo:hi] = a.reshape(na, nm, hi - lo)
        row = np.empty(o)
        views = tuple(row[lo:hi].reshape(a.shape[2:]) for a, (lo, hi) in
                      zip(srcs, spans, strict=True))
        packed = (P, views, row, np.empty(o))
        self._scratch["packed"] = (srcs, packed, spans[1])
        return packed

    def lookup(self, alt: float, mach: float, K_out, x_out, u_out, tau_out, bact_out) -> None:
        """Bilinear interpolation of every scheduled quantity into the outputs.

        Per tick: the quantities of a grid point are packed in one row, blended
        at once into a scratch row kept with the schedule and copied out, so
        nothing is allocated after the first call. Every element is
        ``((a w00 + b w01) + c w10) + d w11``, as blending each array on its
        own gives.
        """
        i, j, fa, fm = self._weights(alt, mach)
        P, v, row, tmp = self._packed()
        _blend_span(P, i, j, fa, fm, row, 0, row.shape[0], tmp)
        np.copyto(K_out, v[0])
        np.copyto(x_out, v[1])
        np.copyto(u_out, v[2])
        np.copyto(tau_out, v[3])
        np.copyto(bact_out, v[4])

    def lookup_trim_state(self, alt: float, mach: float, x_out: np.ndarray) -> None:
        """The trim state (12) alone, as :meth:`lookup` interpolates it (bit for bit)."""
        i, j, fa, fm = self._weights(alt, mach)
        P, v, row, tmp = self._packed()
        lo = self._scratch["packed"][2]
        _blend_span(P, i, j, fa, fm, row, lo[0], lo[1], tmp)
        np.copyto(x_out, v[1])

    def lookup_flap_curve(self, alt: float, mach: float, out: np.ndarray) -> None:
        """Bilinear interpolation of the flap's load curve ``D_flap`` (nf, 6) into ``out``."""
        i, j, fa, fm = self._weights(alt, mach)
        c = self._scratch.get("flap")
        if c is None or c[0] is not self.D_flap:
            na, nm = self.D_flap.shape[:2]
            c = self._scratch["flap"] = (self.D_flap,
                                         np.ascontiguousarray(self.D_flap.reshape(na, nm, -1)),
                                         np.empty(out.size))
        if out.flags.c_contiguous and out.dtype == np.float64:
            _blend_span(c[1], i, j, fa, fm, out.reshape(-1), 0, out.size, c[2])
        else:
            flat = np.empty(out.size)
            _blend_span(c[1], i, j, fa, fm, flat, 0, out.size, c[2])
            out[...] = flat.reshape(out.shape)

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


def _bracket_list(g: list[float], grid: np.ndarray, x: float) -> tuple[int, float]:
    """:func:`_bracket` on the grid as a list of floats (no numpy call per tick).

    The same cell and fraction: ``bisect_left`` is ``searchsorted``'s left
    side for a number, and the fraction is the same double arithmetic. A NaN
    goes through :func:`_bracket` as before.
    """
    n = len(g)
    if n == 1:
        return 0, 0.0
    if x != x:
        return _bracket(grid, x)
    if x <= g[0]:
        return 0, 0.0
    if x >= g[-1]:
        return n - 2, 1.0
    i = bisect_left(g, x) - 1
    return i, float((x - g[i]) / (g[i + 1] - g[i]))


def _blend_row_np(P: np.ndarray, i: int, j: int, fa: float, fm: float, out: np.ndarray,
                  tmp: np.ndarray) -> None:
    # a grid of one value in a direction: its neighbour is itself (weight 0)
    i1 = i + 1 if i + 1 < P.shape[0] else i
    j1 = j + 1 if j + 1 < P.shape[1] else j
    np.multiply(P[i, j], (1 - fa) * (1 - fm), out=out)
    np.multiply(P[i, j1], (1 - fa) * fm, out=tmp)
    out += tmp
    np.multiply(P[i1, j], fa * (1 - fm), out=tmp)
    out += tmp
    np.multiply(P[i1, j1], fa * fm, out=tmp)
    out += tmp


def _blend_span_np(P: np.ndarray, i: int, j: int, fa: float, fm: float, out: np.ndarray,
                   k0: int, k1: int, tmp: np.ndarray) -> None:
    _blend_row_np(P[:, :, k0:k1], i, j, fa, fm, out[k0:k1], tmp[k0:k1])


def _blend_span_jit():
    from src_common.jit import HAVE_NUMBA, njit

    if not HAVE_NUMBA:
        return _blend_span_np

    @njit
    def blend(P, i, j, fa, fm, out, k0, k1, tmp):
        i1 = i + 1 if i + 1 < P.shape[0] else i
        j1 = j + 1 if j + 1 < P.shape[1] else j
        w00 = (1 - fa) * (1 - fm)
        w01 = (1 - fa) * fm
        w10 = fa * (1 - fm)
        w11 = fa * fm
        for k in range(k0, k1):
            v = P[i, j, k] * w00
            v = v + P[i, j1, k] * w01
            v = v + P[i1, j, k] * w10
            out[k] = v + P[i1, j1, k] * w11

    return blend


#: ``out[k] = P[i,j,k] w00 + P[i,j1,k] w01 + P[i1,j,k] w10 + P[i1,j1,k] w11`` for k in
#: ``k0:k1`` (a compiled loop with numba, else numpy; the same operations in the same
#: order either way); ``k0, k1 = 0, out.shape[0]`` blends the whole row
_blend_span = _blend_span_jit()


def start_flap(sched: GainSchedule, mission) -> float:
    """The schedule's flap trim (rad) at the mission's start altitude and airspeed.

    The flap the aircraft starts with (zero unless the weights schedule a flap
    trim, as ``ours-gust`` does): the in-process scenarios' start trim and the
    SITL simulator's (``sim serve --start-flap-deg``).
    """
    from src_common.atmosphere import isa

    start = mission.start
    kb = (np.zeros_like(sched.K[0, 0]), np.zeros(12), np.zeros(5), np.zeros(6),
          np.zeros((6, 4)))
    sched.lookup(start["altitude_m"], mission.airspeed / isa(start["altitude_m"])[3], *kb)
    return float(kb[2][3])
