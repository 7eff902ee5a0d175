"""Online re-design of the LQ gains, off the control path (the thesis' 5.8, improved).

The thesis re-linearised its model and re-solved the Riccati equation every
0.4 s in flight, on the control path, and suggested (5.8) re-designing only
when the flight condition has moved. This does that:

- :meth:`OnlineResolver.update` is called every tick with the current altitude
  and Mach. It costs two comparisons. When the condition has moved more than
  the configured thresholds from the last design point and no job is running,
  it submits a design job (trim, linearise, LQ) to a separate *process*, so
  the job's Python work never holds the control loop's interpreter lock.
- The result is applied at a deterministic time: ``latency_s`` of HAL time
  after the request. In lockstep the HAL time is simulated, so a run is
  reproducible; if the job has not finished by then (it normally has: a
  design takes about 0.1 s of CPU), the resolver waits for it in lockstep and
  simply keeps the old gains in real time.

The gains it returns replace the schedule's for the rest of the flight (until
the next re-design); see :meth:`flightsw.control.base.ControllerBase.set_design`.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
from dataclasses import dataclass

import numpy as np


@dataclass
class Design:
    """One re-designed operating point (same meaning as the schedule's arrays)."""

    alt: float
    mach: float
    K: np.ndarray
    x_trim: np.ndarray
    u_trim: np.ndarray
    tau_trim: np.ndarray
    B_act: np.ndarray
    stable: bool


def _design_job(airframe_source: str, arch: str, weights_name: str, dt: float,
                actuators: str, alt: float, mach: float,
                maxima: dict[str, float] | None = None) -> Design:
    # runs in the worker process
    from flightsw.control.lq import actuator_effectiveness
    from flightsw.control.schedule import _stability_margin, design_point, trim_control_forces
    from flightsw.control.weights import load_weights
    from src_common.config import load_airframe

    af = load_airframe(airframe_source)
    w = load_weights(weights_name)
    if maxima:
        w = w.with_maxima(maxima)
    K, trim, lin, model = design_point(af, arch, w, alt, mach, dt, actuators)
    return Design(alt, mach, K, np.asarray(trim.x0, float), np.asarray(trim.u0, float),
                  trim_control_forces(af, trim), actuator_effectiveness(lin),
                  _stability_margin(model, K, dt) < 0)


class OnlineResolver:
    """Re-design triggered by a change of flight condition, in a worker process.

    Parameters
    ----------
    airframe_source, arch, weights_name, dt, actuators
        What :func:`flightsw.control.schedule.design_point` needs.
    d_alt_m, d_mach
        Trigger thresholds: a re-design starts when altitude or Mach moved
        this far from the last design point.
    latency_s
        HAL time between request and use of a design (deterministic).
    lockstep
        Wait for a late job (lockstep) or skip it (real time).
    """

    def __init__(self, airframe_source: str, arch: str, weights_name: str, dt: float,
                 actuators: str = "realistic", d_alt_m: float = 250.0, d_mach: float = 0.02,
                 latency_s: float = 0.4, lockstep: bool = True):
        self._args = (airframe_source, arch, weights_name, dt, actuators)
        self.d_alt = d_alt_m
        self.d_mach = d_mach
        self.latency = latency_s
        self.lockstep = lockstep
        self._pool: cf.ProcessPoolExecutor | None = None
        self._job: cf.Future | None = None
        self._due = 0.0
        self._ref_alt = float("nan")
        self._ref_mach = float("nan")
        self.started = False
        #: Bryson maxima changed from the weight set's (the ground's LQ
        #: parameters, :meth:`DesignWeights.with_maxima`); every design uses them
        self.maxima: dict[str, float] = {}
        self._asked = False  # a design is asked for now (request()), whatever the trigger
        self.current: Design | None = None
        self.designs = 0
        self.skipped = 0
        self.failures = 0

    def start(self, alt: float, mach: float) -> None:
        """Anchor the trigger at the initial condition and start the worker."""
        self._ref_alt = alt
        self._ref_mach = mach
        self.started = True
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(max_workers=1,
                                                mp_context=mp.get_context("spawn"))

    def update(self, t: float, alt: float, mach: float) -> Design | None:
        """Per tick. Returns a new design when one becomes due, else None."""
        job = self._job
        if job is not None:
            if t < self._due:
                return None
            if not job.done() and not self.lockstep:
                return None  # real time: never wait on the control path
            self._job = None
            try:
                d = job.result()
            except Exception:  # a failed trim/design keeps the current gains
                self.failures += 1
                return None
            if not d.stable:
                self.failures += 1
                return None
            self.current = d
            self.designs += 1
            return d
        if (self._asked or abs(alt - self._ref_alt) > self.d_alt
                or abs(mach - self._ref_mach) > self.d_mach):
            if self._pool is None:
                self.start(alt, mach)
            self._asked = False
            self._ref_alt = alt
            self._ref_mach = mach
            self._job = self._pool.submit(_design_job, *self._args, alt, mach,
                                          dict(self.maxima))
            self._due = t + self.latency
        return None

    def request(self, maxima: dict[str, float]) -> None:
        """Design with these Bryson maxima from now on, the first at the next
        :meth:`update` (a job already running finishes with the old ones and
        is followed by the new one)."""
        self.maxima = dict(maxima)
        self._asked = True

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
