import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

os.environ.setdefault("MPLBACKEND", "Agg")


#: modules whose single tests fly minutes of simulated time (seen with
#: ``--durations``): started before every other slow test
HEAVY_FIRST = ("tests/flightsw/test_scenarios.py", "tests/flightsw/test_sitl_vehicle.py",
               "tests/flightsw/test_stuck_flight.py", "tests/flightsw/test_vehicle_port.py")


def pytest_collection_modifyitems(config, items):
    """Long tests first (the :data:`HEAVY_FIRST` modules, then those marked ``slow``,
    each in its own order), so that with ``-n 2`` no long flight starts near the end
    and leaves one worker alone with it: the suite's wall time is then close to its
    CPU time over the workers."""
    def rank(it) -> int:
        if it.nodeid.split("::")[0] in HEAVY_FIRST:
            return 0
        return 1 if it.get_closest_marker("slow") is not None else 2

    items.sort(key=rank)  # stable: the collection order within each rank
