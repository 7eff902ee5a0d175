"""``thesis-force``: the thesis' LQ on body forces and moments (its 6.1).

``tau = -K e`` with the 12-state error (Figure B.14; optionally plus the
scheduled trim forces), output as six body forces and moments for the
force-input airframe. Without the trim term the loop needs a standing error
to supply the trim forces: the thesis' 5 m.
"""

from __future__ import annotations

import numpy as np

from flightsw.control.base import ControllerBase
from flightsw.control.schedule import GainSchedule


class ThesisForceController(ControllerBase):
    """The thesis' force-input loop: six body forces and moments, no allocation.

    Parameters
    ----------
    schedule
        Gain schedule of ``thesis-force``.
    trim_feedforward
        Add the scheduled trim forces ``tau_trim`` to ``-K e`` (the thesis'
        Figure B.14 applies ``-K e`` alone: ``False``).

    Nothing saturates and no integrator is held: the forces are applied as
    commanded. There is no flight-path feed-forward (the thesis' 6.1.2
    descent error).
    """

    def __init__(self, schedule: GainSchedule, trim_feedforward: bool = True):
        super().__init__(schedule)
        self.trim_ff = bool(trim_feedforward)

    def allocate(self, dt: float) -> np.ndarray:
        """The six body forces and moments (``out``, plus ``tau_trim`` with the feed-forward)."""
        out = self.out
        if self.trim_ff:
            out += self.tau_trim
        return out

    @property
    def output(self) -> np.ndarray:
        """The tick's output: six body forces and moments (``out``)."""
        return self.out
