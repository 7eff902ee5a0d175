"""``python -m flightsw``: scenarios, SITL flights and the flight software.

Subcommands::

    flightsw scenario NAME [--arch A] [--actuators M] [--turbulence L] [--seed N]
                           [--turbulence-start stationary|rest] [--json] [--plot DIR]
    flightsw scenario --list
    flightsw sitl [--mission FILE] [--lockstep|--realtime] [--speed X] [--duration S]
                  [--out DIR]
    flightsw run --config FILE
"""

from __future__ import annotations

import argparse
import json
import sys

from sim.config import ConfigError


def _scenario(argv: list[str]) -> int:
    from flightsw.control.schedule import ARCHS
    from flightsw.scenario import TURBULENCE, fly, load_scenario, scenario_names
    from sim.model import TURBULENCE_STARTS

    ap = argparse.ArgumentParser(prog="python -m flightsw scenario",
                                 description="Fly a closed-loop scenario in-process.")
    ap.add_argument("name", nargs="?", help="scenario name (see --list) or YAML file")
    ap.add_argument("--list", action="store_true", help="list the scenarios")
    ap.add_argument("--arch", default="lq-alloc", choices=ARCHS)
    ap.add_argument("--actuators", default="realistic", choices=("instant", "realistic"))
    ap.add_argument("--turbulence", default="none", choices=TURBULENCE)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--turbulence-start", choices=TURBULENCE_STARTS, default=None,
                    help="Dryden filters at rest at t = 0 (the thesis' Simulink blocks) or "
                         "stationary (the aircraft starts inside a gust); default: the "
                         "scenario's")
    ap.add_argument("--duration", type=float, default=None, help="override, s")
    ap.add_argument("--resolve", action="store_true",
                    help="online re-design when the flight condition moves (off the control path)")
    ap.add_argument("--json", action="store_true", help="print the metrics as JSON")
    ap.add_argument("--plot", metavar="DIR", help="write figures like the thesis' into DIR")
    a = ap.parse_args(argv)
    if a.list:
        for n in scenario_names():
            print(f"{n:12s} {load_scenario(n).description}")
        return 0
    if not a.name:
        ap.error("a scenario name is required (or --list)")
    scn = load_scenario(a.name)
    res = fly(scn, arch=a.arch, actuators=a.actuators, turbulence=a.turbulence, seed=a.seed,
              duration_s=a.duration, resolve=a.resolve, turbulence_start=a.turbulence_start)
    m = res["metrics"]
    m["thesis"] = scn.thesis
    if a.plot:
        from flightsw.plots import plot_flight

        m["plots"] = plot_flight(res["log"], a.plot, f"{scn.name}-{a.arch}-{a.actuators}"
                                 f"-{a.turbulence}", title=scn.description)
    if a.json:
        print(json.dumps(m, indent=2))
    else:
        for k, v in m.items():
            print(f"{k:28s} {v}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cmds = ("scenario", "sitl", "run")
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in cmds:
        print(__doc__.strip())
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    cmd, rest = argv[0], argv[1:]
    try:
        if cmd == "scenario":
            return _scenario(rest)
        if cmd == "sitl":
            from flightsw.sitl import main as sitl_main

            return sitl_main(rest)
        from flightsw.app import main as run_main

        return run_main(rest)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
