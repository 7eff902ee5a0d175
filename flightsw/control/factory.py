"""The controller of a gain schedule's architecture (:data:`flightsw.control.schedule.ARCHS`).

``thesis-force``: :class:`~flightsw.control.thesis_force.ThesisForceController`;
``thesis-pinv``: :class:`~flightsw.control.thesis_pinv.ThesisPinvController`;
``lq-alloc``: :class:`~flightsw.control.lq_alloc.LqAllocController`. All behind
:class:`~flightsw.control.base.ControllerBase`.
"""

from __future__ import annotations

from flightsw.control.base import ControllerBase
from flightsw.control.schedule import ARCHS, GainSchedule


def make_controller(schedule: GainSchedule, airframe,
                    trim_feedforward: bool = True) -> ControllerBase:
    """The controller for ``schedule.arch``, with its allocator, for ``airframe``.

    Parameters
    ----------
    schedule
        The architecture's gain schedule.
    airframe
        The loaded airframe (mass, engine and servos for ``lq-alloc``).
    trim_feedforward
        For the thesis architectures: add the scheduled trim forces to ``-K e``
        (``config/control/lq.yaml`` ``trim_feedforward``); ``lq-alloc``
        always commands about the trim.
    """
    arch = schedule.arch
    if arch == "thesis-force":
        from flightsw.control.thesis_force import ThesisForceController

        return ThesisForceController(schedule, trim_feedforward)
    if arch == "thesis-pinv":
        from flightsw.control.thesis_pinv import ThesisPinvController

        return ThesisPinvController.for_schedule(schedule, trim_feedforward)
    if arch == "lq-alloc":
        from flightsw.control.lq_alloc import LqAllocController

        return LqAllocController.for_airframe(schedule, airframe)
    raise ValueError(f"the schedule's architecture must be one of {ARCHS}; got {arch!r}")
