"""``thesis-pinv``: the thesis' force LQ allocated by the pseudo-inverse (its 6.2/6.3).

The same ``tau`` as ``thesis-force`` (:mod:`flightsw.control.thesis_force`),
allocated by the pseudo-inverse of the 6x4 control matrix (5.16),
``u = B+ tau``, then clipped. Six demands from four controls have no exact
solution (5.7): that is the flaw the thesis names, and it is reproduced here
on purpose.
"""

from __future__ import annotations

import numpy as np

from flightsw.control.allocation import PseudoInverseAllocator, load_allocation_config
from flightsw.control.base import ACT, ControllerBase
from flightsw.control.schedule import B_ACT_INPUTS, GainSchedule


class ThesisPinvController(ControllerBase):
    """The thesis' loop on the airframe's actuators through ``u = B+ tau``.

    Parameters
    ----------
    schedule
        Gain schedule of ``thesis-pinv``.
    allocator
        A :class:`~flightsw.control.allocation.PseudoInverseAllocator` in the
        virtual (force) space over the schedule's ``B_act`` inputs
        (:meth:`for_schedule` builds it).
    trim_feedforward
        Add the scheduled trim forces ``tau_trim`` to ``-K e``.

    The flap is not allocated: it stays at its scheduled trim. Six demands
    from four inputs leave something unmet every tick, so the loop counts as
    saturated (and both integrators hold) while an input's bound binds.
    """

    def __init__(self, schedule: GainSchedule, allocator: PseudoInverseAllocator,
                 trim_feedforward: bool = True):
        super().__init__(schedule)
        self.trim_ff = bool(trim_feedforward)
        self.allocator = allocator
        names = allocator.config.inputs
        if tuple(names) != B_ACT_INPUTS:
            raise ValueError(f"the pseudo-inverse allocates the columns of B_act, "
                             f"{B_ACT_INPUTS}; got {names}")
        #: contract index of each allocator input
        self._act_of = np.array([ACT[n] for n in names], dtype=np.int64)
        self._flap = ACT["flap"]
        self._u_alloc = np.zeros(len(names))  # the allocator's last command, its order

    @classmethod
    def for_schedule(cls, schedule: GainSchedule,
                     trim_feedforward: bool = True) -> ThesisPinvController:
        """With the pseudo-inverse of ``config/control/allocation.yaml``'s inputs."""
        # the thesis allocates the total demand: u = pinv(B) tau (5.9)
        alloc = PseudoInverseAllocator(schedule.B_act[0, 0], load_allocation_config(),
                                       demand_space="virtual")
        alloc.set_operating_point(np.zeros(alloc.n))
        return cls(schedule, alloc, trim_feedforward)

    def reset(self, u_now: np.ndarray) -> None:
        super().reset(u_now)
        self._u_alloc[:] = u_now[self._act_of]

    def allocate(self, dt: float) -> np.ndarray:
        """``u = B+ (out + tau_trim)``, clipped to the limits; returns ``u_cmd``."""
        out = self.out
        if self.trim_ff:
            out += self.tau_trim
        al = self.allocator
        al.set_effectiveness(self.B_act)
        a = al.allocate(out, self._u_alloc, dt)
        self._u_alloc[:] = a.u
        self.u_cmd[self._flap] = self.u_trim[self._flap]  # the scheduled flap trim
        np.put(self.u_cmd, self._act_of, a.u)
        self.unmet[:] = a.unmet
        # six demands from four inputs: something is always unmet; the
        # thesis' loop counts as saturated when a bound binds
        self.saturated = self.hold_lon = self.hold_lat = bool(a.saturated.any())
        return self.u_cmd
