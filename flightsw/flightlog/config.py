"""``config/flightlog.yaml``: the flight log's rotation, flushing and ring sizes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from src_common.config import ConfigError, Section, config_dir, load_yaml

#: The issue's bound: a SIGKILL loses at most this much of the flight.
MAX_LOSS_S = 1.0

_KEYS = ("subdir", "rotate_mb", "flush_interval_s", "fsync", "ring_capacity", "drain_rate_hz",
         "chunk_records")


@dataclass(frozen=True)
class FlightLogConfig:
    source: str
    subdir: str  # log folder inside a run's output folder
    rotate_bytes: int
    flush_interval_s: float
    fsync: bool
    ring_capacity: int  # records
    drain_rate_hz: float
    chunk_records: int

    @property
    def max_loss_s(self) -> float:
        """Most of the flight a SIGKILL can lose: undrained plus unflushed records."""
        return self.flush_interval_s + 1.0 / self.drain_rate_hz


def parse_flightlog_config(data: dict, path: str | Path = "<dict>",
                           control_rate_hz: float | None = None) -> FlightLogConfig:
    """Validate a flight log config mapping.

    ``control_rate_hz`` (the rate records are published at), when given, also
    checks that the ring holds two drain periods of records, so a drain that
    runs one period late loses none.
    """
    root = Section(data, path)
    for k in data:
        if k not in _KEYS:
            raise ConfigError(path, str(k), f"unknown key; expected one of {_KEYS}")
    subdir = root.str("subdir")
    if not subdir or Path(subdir).is_absolute() or ".." in Path(subdir).parts:
        raise ConfigError(path, "subdir", f"expected a relative folder name, got {subdir!r}")
    rotate_mb = root.float("rotate_mb", positive=True)
    flush = root.float("flush_interval_s", positive=True, max=MAX_LOSS_S)
    drain = root.float("drain_rate_hz", positive=True)
    if flush + 1.0 / drain > MAX_LOSS_S + 1e-12:
        raise ConfigError(path, "flush_interval_s",
                          f"flush_interval_s + 1/drain_rate_hz = {flush + 1.0 / drain:g} s; "
                          f"must be <= {MAX_LOSS_S:g} s (the most a SIGKILL may lose)")
    cap = root.int("ring_capacity", min=2)
    if control_rate_hz is not None:
        need = 2.0 * control_rate_hz / drain
        if cap < need:
            raise ConfigError(path, "ring_capacity",
                              f"must hold two drain periods ({need:g} records at "
                              f"{control_rate_hz:g} Hz drained at {drain:g} Hz), got {cap}")
    chunk = root.int("chunk_records", min=1)
    rotate_bytes = int(rotate_mb * 1024 * 1024)
    if rotate_bytes < 1:
        raise ConfigError(path, "rotate_mb", f"must be at least one byte, got {rotate_mb}")
    return FlightLogConfig(source=str(path), subdir=subdir, rotate_bytes=rotate_bytes,
                           flush_interval_s=flush, fsync=root.bool("fsync"), ring_capacity=cap,
                           drain_rate_hz=drain, chunk_records=chunk)


def load_flightlog_config(name_or_path: str | Path = "flightlog",
                          control_rate_hz: float | None = None) -> FlightLogConfig:
    """Load ``config/flightlog.yaml`` (or a path); errors are ``ConfigError``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        path = p
    else:
        path = config_dir() / f"{p}.yaml"
        if not path.exists():
            raise ConfigError(name_or_path, "<file>", f"no such config {path}")
    return parse_flightlog_config(load_yaml(path), path, control_rate_hz)
