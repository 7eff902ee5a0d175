"""``python -m flightsw schedule``: build, show and check the gain-schedule file.

The flight software flies a gain schedule designed offline with the whole
simulator. ``build`` designs it for a flight config and writes it with the
content hash of every input of the design; ``show`` prints what a file holds;
``check`` says whether a file is still the design of the inputs on this
machine (and of a flight config). See docs/schedule.md.

Commands::

    schedule build [--config FLIGHTCFG] [--out FILE]
    schedule show FILE [--json]
    schedule check FILE [--config FLIGHTCFG] [--json]

FLIGHTCFG is a name under config/flight/ (default: sitl) or a YAML path.
Exit codes: 0 done / fresh; 1 stale or mismatched (check), a closed-loop
unstable design point (build: the file is still written); 2 a usage or
config error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from flightsw.control import artifact as art
from flightsw.launch import EXIT_USAGE, Parser, command_name

NAME = "flightsw schedule"


def _err(msg: str) -> int:
    print(f"{NAME}: {msg}", file=sys.stderr)
    return EXIT_USAGE


def _grid_text(alts, machs) -> str:
    return (f"{len(alts)} x {len(machs)} = {len(alts) * len(machs)} points "
            f"(alt {', '.join(f'{a:g}' for a in alts)} m; "
            f"Mach {', '.join(f'{m:g}' for m in machs)})")


# --------------------------------------------------------------------------- build


def _build(a: argparse.Namespace) -> int:
    spec = art.flight_schedule_spec(a.config)
    out = Path(a.out) if a.out else art.default_schedule_path(a.config)
    n = len(spec.alts) * len(spec.machs)
    print(f"{NAME} build: flight config {a.config}: airframe {spec.airframe}, arch {spec.arch}, "
          f"weights {spec.weights}, actuators {spec.actuators}, dt {spec.dt:g} s, "
          f"{_grid_text(spec.alts, spec.machs)}", file=sys.stderr)
    t0 = time.monotonic()
    t_pt = [t0]
    print(f"  designing {n} points (the first also loads the simulator and its numba kernels: "
          f"up to a minute when numba's cache is cold)", file=sys.stderr, flush=True)

    def progress(done: int, total: int, alt: float, mach: float, cl: float) -> None:
        now = time.monotonic()
        print(f"  point {done}/{total}: alt {alt:g} m, Mach {mach:g}: max closed-loop real part "
              f"{cl:+.4f} 1/s ({now - t_pt[0]:.1f} s)", file=sys.stderr, flush=True)
        t_pt[0] = now

    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    try:
        sched, prov = art.build_artifact(spec, out, built_at=stamp, progress=progress)
    except KeyboardInterrupt:
        print(f"{NAME}: interrupted; {out} not written", file=sys.stderr)
        return 130
    worst = float(np.max(sched.max_cl_real))
    stable = worst < 0
    print(f"wrote {out}: {n} points, max closed-loop real part {worst:+.4f} 1/s "
          f"({'stable' if stable else 'UNSTABLE'}), key {prov.key[:16]}, "
          f"{time.monotonic() - t0:.1f} s")
    if not stable:
        bad = int(np.sum(sched.max_cl_real >= 0))
        print(f"{NAME}: {out}: {bad} of {n} design points are closed-loop unstable; "
              f"the pre-arm check refuses them", file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------- show


def _show_dict(path: Path, sched, prov: art.Provenance) -> dict:
    points = [{"alt_m": float(alt), "mach": float(mach),
               "max_cl_real": float(sched.max_cl_real[i, j]),
               "stable": bool(sched.max_cl_real[i, j] < 0)}
              for i, alt in enumerate(sched.alts) for j, mach in enumerate(sched.machs)]
    return {"file": str(path), "provenance": prov.to_dict(),
            "grid": {"alt_m": [float(v) for v in sched.alts],
                     "mach": [float(v) for v in sched.machs]},
            "states": list(sched.states), "inputs": list(sched.inputs),
            "stable": bool(np.all(sched.max_cl_real < 0)), "points": points}


def _show(a: argparse.Namespace) -> int:
    sched, prov = art.read_artifact(a.file)
    d = _show_dict(Path(a.file), sched, prov)
    if a.json:
        print(json.dumps(d, indent=2))
        return 0
    s = prov.spec
    print(f"file          {a.file}")
    print(f"key           {prov.key}")
    print(f"built at      {prov.built_at or '-'} (version {prov.version or '-'}, "
          f"commit {prov.git_commit or '-'})")
    print(f"flight config {s.config or '- (cache)'}")
    print(f"airframe      {s.airframe} ({prov.airframe_name})")
    print(f"design        arch {s.arch}, weights {s.weights}, actuators {s.actuators}, "
          f"dt {'continuous' if s.dt is None else f'{s.dt:g} s'}")
    print(f"grid          {_grid_text(sched.alts, sched.machs)}")
    print("inputs (sha256):")
    for name, h in prov.inputs.items():
        loc = prov.locations.get(name)
        where = art._display(loc) if loc else (
            f"{sum(art._in_group(r, name) for r in prov.files)} files"
            if name in art.CODE_GROUPS else "")
        print(f"  {name:22s} {h[:16]}  {where or '(the design above)'}")
    print("stability (max closed-loop real part, 1/s):")
    for p in d["points"]:
        print(f"  alt {p['alt_m']:8g} m  Mach {p['mach']:5.3f}  {p['max_cl_real']:+.4f}"
              f"{'' if p['stable'] else '  UNSTABLE'}")
    return 0


# --------------------------------------------------------------------------- check


def _check(a: argparse.Namespace) -> int:
    expect = art.flight_schedule_spec(a.config).expect() if a.config else None
    sched, prov = art.read_artifact(a.file, a.config)
    res = art.check_provenance(prov, expect)
    config = a.config or prov.spec.config
    if a.json:
        print(json.dumps({"file": a.file, "fresh": res.fresh, "changed": list(res.changed),
                          "mismatched": list(res.mismatched), "checked": list(res.checked),
                          "unchecked": list(res.unchecked),
                          "rebuild": None if res.fresh else art.rebuild_command(config, a.file)},
                         indent=2))
    elif res.fresh:
        print(f"{a.file}: fresh (key {prov.key[:16]}; checked {', '.join(res.checked)})")
    else:
        for m in res.mismatched:
            print(f"  built for {m}")
        for c in res.changed:
            print(f"  changed: {c}")
        print(f"{a.file}: stale; rebuild it with: {art.rebuild_command(config, a.file)}")
    if res.unchecked and not a.json:
        print(f"  not checked (absent here): {', '.join(res.unchecked)}")
    return 0 if res.fresh else 1


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    """``python -m flightsw schedule ...``; returns the exit code."""
    ap = Parser(
        prog=f"{command_name()} schedule",
        description="Build, show and check the gain-schedule file the flight software flies.",
        epilog="exit codes: 0 done or fresh; 1 stale or mismatched (check) or an unstable "
               "design point (build); 2 a usage or config error. See docs/schedule.md.")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="{build,show,check}")
    b = sub.add_parser("build", help="design the schedule for a flight config and write it",
                       description="Design the gain schedule of a flight config with the "
                                   "simulator (tens of seconds) and write it with its "
                                   "provenance.")
    b.add_argument("--config", default=art.DEFAULT_FLIGHT_CONFIG, metavar="FLIGHTCFG",
                   help="flight config: name under config/flight/ or a YAML path "
                        "(default: %(default)s)")
    b.add_argument("--out", metavar="FILE",
                   help="output .npz (default: the config's schedule_file, else "
                        "out/schedule/<config>.npz)")
    s = sub.add_parser("show", help="print a schedule file's provenance, grid and stability")
    s.add_argument("file", metavar="FILE")
    s.add_argument("--json", action="store_true", help="print as JSON")
    c = sub.add_parser("check", help="is a schedule file still the design of this machine's "
                                     "inputs (and of a flight config)?",
                       description="Exit 0 when fresh, 1 when stale (the changed inputs are "
                                   "named) or built for another flight config.")
    c.add_argument("file", metavar="FILE")
    c.add_argument("--config", metavar="FLIGHTCFG",
                   help="also compare with this flight config (airframe, arch, weights, dt, "
                        "grid)")
    c.add_argument("--json", action="store_true", help="print as JSON")
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    try:
        return {"build": _build, "show": _show, "check": _check}[a.cmd](a)
    except ValueError as exc:  # ScheduleError and the spec's checks: one line, no traceback
        return _err(str(exc))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
