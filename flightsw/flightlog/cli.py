"""``python -m flightsw log FILE|DIR [--json] [--csv OUT.csv]``: summarise or export a flight log.

The summary is made from the records alone (``summarise``); ``--json``
prints it as JSON, ``--csv`` writes one row per record with named columns
(``nav.alpha``, ``u_out.throttle``, ...).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.flightlog.format import FlightLogError
from flightsw.flightlog.reader import FlightLog, read_log
from flightsw.launch import EXIT_USAGE, Parser, command_name

NAME = "flightsw log"

MAX_GAPS_LISTED = 20


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def summarise(log: FlightLog) -> dict[str, Any]:
    """Facts about a flight log, every value JSON-safe (non-finite numbers are null).

    Times are HAL times (``t``) unless named ``t_mission``; ``duration_s`` is
    the time the records span, ``t_last - t_first``.
    """
    r = log.records
    n = int(r.shape[0])
    names = r.dtype.names or ()
    out: dict[str, Any] = {
        "files": log.files,
        "flight_id": log.flight_id,
        "records": n,
        "chunks": log.chunks,
        "truncated": log.truncated,
        "skipped_chunks": log.skipped_chunks,
        "other_flights": log.other_flights,
        "meta": log.meta,
    }
    t = r["t"] if "t" in names else np.zeros(n)
    out["t_first"] = _finite(t[0]) if n else None
    out["t_last"] = _finite(t[-1]) if n else None
    out["duration_s"] = _finite(t[-1] - t[0]) if n else 0.0
    if "t_mission" in names:
        out["t_mission_last"] = _finite(r["t_mission"][-1]) if n else None
    if "tick" in names:
        tick = r["tick"].astype(np.int64)
        d = np.diff(tick)
        gap_at = np.flatnonzero(d > 1)
        out["tick_first"] = int(tick[0]) if n else None
        out["tick_last"] = int(tick[-1]) if n else None
        out["missing_ticks"] = int(np.sum(d[gap_at] - 1))
        out["tick_gaps"] = [[int(tick[i]), int(d[i] - 1)] for i in gap_at[:MAX_GAPS_LISTED]]
        out["tick_gap_count"] = int(gap_at.size)
        out["tick_backsteps"] = int(np.count_nonzero(d <= 0))
    if "mode" in names:
        mode = r["mode"].astype(int)
        change = np.flatnonzero(np.diff(mode) != 0) + 1
        idx = np.concatenate(([0], change)) if n else change
        out["modes"] = [[_finite(t[i]), log.mode_name(int(mode[i]))] for i in idx]
        out["final_mode"] = log.mode_name(int(mode[-1])) if n else None
    if "failsafe_flags" in names:
        # every failsafe transition: [t, the sources in force from then on]
        from flightsw.failsafe import source_names

        ff = r["failsafe_flags"].astype(int)
        change = np.flatnonzero(np.diff(ff) != 0) + 1
        idx = np.concatenate(([0], change)) if n and ff[0] else change
        out["failsafe"] = [[_finite(t[i]), source_names(int(ff[i]))] for i in idx]
    if "stuck" in names and n:
        from src_common.state import ACT_NAMES

        m = int(np.bitwise_or.reduce(r["stuck"].astype(int)))
        out["stuck_surfaces"] = [a for i, a in enumerate(ACT_NAMES) if m >> i & 1]
    if "armed" in names:
        out["armed_records"] = int(np.count_nonzero(r["armed"]))
    if "nav_age_s" in names:
        out["max_nav_age_s"] = _finite(np.max(r["nav_age_s"])) if n else None
    if "nav_status" in names:
        codes, counts = np.unique(r["nav_status"], return_counts=True)
        out["nav_status_counts"] = {str(int(c)): int(k) for c, k in zip(codes, counts, strict=True)}
    if "saturated" in names:
        out["saturated_records"] = int(np.count_nonzero(r["saturated"]))
    if "unmet" in names and n:
        axes = log.header.get("elements", {}).get("unmet") or [str(i) for i in range(6)]
        peak = np.max(np.abs(r["unmet"]), axis=0)
        out["max_abs_unmet"] = {a: _finite(v) for a, v in zip(axes, peak, strict=False)}
    if "health" in names:
        out["health_nonzero_records"] = int(np.count_nonzero(r["health"]))
        out["final_health"] = int(r["health"][-1]) if n else None
    for k in ("slips", "overruns", "events"):
        if k in names:
            out[f"final_{k}"] = int(r[k][-1]) if n else None
    return out


def csv_columns(log: FlightLog) -> list[tuple[str, str, int | None]]:
    """``(column name, field, element index or None)`` for every CSV column."""
    elements = log.header.get("elements", {})
    cols: list[tuple[str, str, int | None]] = []
    dt = log.records.dtype
    for name in dt.names:
        if name.startswith("_"):
            continue
        shape = dt.fields[name][0].shape
        if not shape:
            cols.append((name, name, None))
            continue
        sub = elements.get(name) or [str(i) for i in range(int(np.prod(shape)))]
        cols.extend((f"{name}.{e}", name, i) for i, e in enumerate(sub))
    return cols


def write_csv(log: FlightLog, out: str | Path) -> int:
    """One row per record, named columns; returns the number of rows."""
    cols = csv_columns(log)
    r = log.records
    table = np.empty((r.shape[0], len(cols)))
    fmt = []
    for j, (_, field, i) in enumerate(cols):
        v = r[field] if i is None else r[field].reshape(r.shape[0], -1)[:, i]
        table[:, j] = v
        fmt.append("%d" if r.dtype.fields[field][0].base.kind in "iub" else "%.15g")
    np.savetxt(out, table, delimiter=",", fmt=fmt, header=",".join(c[0] for c in cols),
               comments="")
    return int(r.shape[0])


def _print_human(s: dict[str, Any]) -> None:
    print(f"flight {s['flight_id']}: {s['records']} records in {len(s['files'])} file(s), "
          f"{s['duration_s']:.3f} s" + (", TRUNCATED (last chunk skipped)" if s["truncated"]
                                        else ""))
    for f in s["files"]:
        print(f"  {f}")
    if s.get("other_flights"):
        print(f"  (also in this folder: flights {', '.join(s['other_flights'])})")
    keys = ("t_first", "t_last", "t_mission_last", "tick_first", "tick_last", "missing_ticks",
            "tick_gap_count", "tick_backsteps", "final_mode", "max_nav_age_s",
            "saturated_records", "health_nonzero_records", "final_health", "final_slips",
            "final_overruns", "final_events", "skipped_chunks")
    for k in keys:
        if k in s:
            print(f"{k:24s} {s[k]}")
    for t, src in s.get("failsafe", []):
        print(f"failsafe at {t:.2f} s: {', '.join(src) or 'none in force'}")
    if s.get("modes") is not None:
        print("modes:")
        for t, m in s["modes"]:
            print(f"  {t:10.3f} s  {m}" if t is not None else f"  {'?':>10s}    {m}")
    for k, v in s.get("meta", {}).items():
        print(f"meta.{k:19s} {v}")


def main(argv: list[str] | None = None) -> int:
    ap = Parser(
        prog=f"{command_name()} log",
        description="Summarise a flight log (a .srclog file, or a run's folder: its "
                    "*.srclog files, or those in its log/ folder), or export it as CSV.",
        epilog="exit codes: 0 done; 2 a bad argument, or a file that is not a readable "
               "flight log (named, with the byte offset of the damage).")
    ap.add_argument("path", help="flight log file, or a folder holding one")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    ap.add_argument("--csv", metavar="OUT.csv", help="write every record as a CSV row")
    ap.add_argument("--salvage", action="store_true",
                    help="skip damaged chunks in the middle of a file instead of stopping")
    ap.add_argument("--flight", metavar="ID", help="flight id (prefix) when the folder holds "
                                                   "several flights; default the last")
    a = ap.parse_args(argv)
    try:
        log = read_log(a.path, salvage=a.salvage, flight=a.flight)
        s = summarise(log)
        if a.csv:
            s["csv"] = str(a.csv)
            s["csv_rows"] = write_csv(log, a.csv)
    except FlightLogError as exc:
        print(f"{NAME}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"{NAME}: {exc.filename or a.csv}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    if a.json:
        print(json.dumps(s, indent=2, allow_nan=False))
    else:
        _print_human(s)
        if a.csv:
            print(f"wrote {s['csv_rows']} rows to {s['csv']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
