"""Crash-safe, append-only flight log of every control tick (``docs/flightlog.md``).

- :class:`FlightLogWriter` appends chunks of records to rotated ``.srclog`` files;
- :func:`read_log` reads a file or a run's folder back (:class:`FlightLog`);
- :class:`FlightLogTask` drains the chain's :class:`flightsw.record.RecordRing`
  into a writer, as an executive task;
- :func:`load_flightlog_config` reads ``config/flightlog.yaml``;
- :func:`flight_arrays` turns records into the SITL summary's and plots' arrays;
- ``cli.main`` is ``python -m flightsw log``.
"""

from flightsw.flightlog.config import FlightLogConfig, load_flightlog_config
from flightsw.flightlog.convert import flight_arrays
from flightsw.flightlog.format import FlightLogError
from flightsw.flightlog.reader import FlightLog, read_log
from flightsw.flightlog.task import FlightLogTask
from flightsw.flightlog.writer import FlightLogWriter, log_files

__all__ = ["FlightLog", "FlightLogConfig", "FlightLogError", "FlightLogTask", "FlightLogWriter",
           "flight_arrays", "load_flightlog_config", "log_files", "read_log"]
