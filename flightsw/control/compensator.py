"""Series compensator on the symmetric elevon command (issue 14: the delay margin).

The LQ state feedback with 6 dB of downward gain margin around the airframe's
pitch divergence (+13 to +19 rad/s) has to cross over above the pole, where
the servo and the 100 Hz hold cost it phase: docs/margins.md shows that no
proportional loop reaches a 30 ms delay margin at the fastest-diverging
schedule nodes. A dynamic compensator can: a lag below the pole keeps the
low-frequency gain (the gain-reduction margin) while the loop gain falls
towards crossover, and a lead above it returns the phase the lag took.

The compensator is a continuous transfer function given by its DC gain, zeros
and poles (rad/s, all real and positive: minimum phase and stable),

    F(s) = gain * prod(1 + s / z_i) / prod(1 + s / p_i),

discretised with the bilinear (Tustin) transform at the control period. It
acts on the symmetric part ``s = (du_eL + du_eR) / 2`` of the LQ's command
about trim and leaves the antisymmetric part (roll) alone:
``du_eL += F(s) - s``, ``du_eR += F(s) - s``. :func:`discretise` is the one
realisation both the controller and the margins' linear model use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CompensatorSpec:
    """``F(s) = gain prod(1 + s/z) / prod(1 + s/p)``; rad/s, as many zeros as poles."""

    gain: float
    zeros_rad_s: tuple[float, ...]
    poles_rad_s: tuple[float, ...]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain > 0.0):
            raise ValueError(f"gain must be finite and > 0, got {self.gain!r}")
        if len(self.zeros_rad_s) != len(self.poles_rad_s) or not self.poles_rad_s:
            raise ValueError("as many zeros as poles, at least one of each (a proper, "
                             f"biproper filter); got {len(self.zeros_rad_s)} zeros and "
                             f"{len(self.poles_rad_s)} poles")
        for what, vals in (("zeros_rad_s", self.zeros_rad_s), ("poles_rad_s", self.poles_rad_s)):
            for v in vals:
                if not (math.isfinite(v) and v > 0.0):
                    raise ValueError(f"{what}: every corner must be finite and > 0 rad/s "
                                     f"(minimum phase, stable), got {v!r}")


def discretise(spec: CompensatorSpec, dt: float,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Tustin realisation ``x+ = A x + B s``, ``y = C x + D s`` of ``spec`` at ``dt``.

    Returns ``(A, B (n,), C (n,), D)``. Its frequency response at ``w`` is the
    continuous one at the pre-warped ``(2 / dt) tan(w dt / 2)``; the DC gain is
    exactly ``spec.gain``.
    """
    from scipy.signal import cont2discrete, tf2ss

    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    num = np.array([1.0])
    den = np.array([1.0])
    for z in spec.zeros_rad_s:
        num = np.polymul(num, [1.0 / z, 1.0])
    for p in spec.poles_rad_s:
        den = np.polymul(den, [1.0 / p, 1.0])
    a, b, c, d = tf2ss(spec.gain * num, den)
    A, B, C, D, _ = cont2discrete((a, b, c, d), dt, method="bilinear")
    return (np.ascontiguousarray(A, float), np.ascontiguousarray(B[:, 0], float),
            np.ascontiguousarray(C[0], float), float(D[0, 0]))


class SymmetricCompensator:
    """The discrete compensator's state and its per-tick step (no allocation)."""

    def __init__(self, spec: CompensatorSpec, dt: float):
        self.spec = spec
        self.dt = float(dt)
        self.A, self.B, self.C, self.D = discretise(spec, dt)
        n = self.B.shape[0]
        self.x = np.zeros(n)
        self._x_next = np.zeros(n)
        # the state held by a unit constant input: (I - A) x = B
        self._x_unit = np.linalg.solve(np.eye(n) - self.A, self.B)

    def reset(self, s0: float = 0.0) -> None:
        """The steady state of a constant input ``s0`` (output ``gain * s0``).

        Engaging with a command already off trim then starts from it instead of
        stepping it through the lead.
        """
        for i in range(self.x.shape[0]):
            self.x[i] = self._x_unit[i] * s0

    def step(self, s: float) -> float:
        """This tick's output for input ``s``; advances the state."""
        A, B, C, x, xn = self.A, self.B, self.C, self.x, self._x_next
        n = x.shape[0]
        y = self.D * s
        for i in range(n):
            y += C[i] * x[i]
            acc = B[i] * s
            for j in range(n):
                acc += A[i, j] * x[j]
            xn[i] = acc
        x[:] = xn
        return y
