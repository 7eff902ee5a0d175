"""``python -m flightsw run --config FILE``: the flight software on the binding its config names.

``hal: sitl`` connects to a simulator already serving (``python -m sim serve``
on the port of ``config/hal/sitl.yaml``); ``hal: hardware`` drives the servo
and ECU outputs and reads the INS of ``config/hal/hardware.yaml``.
"""

from __future__ import annotations

import argparse

from sim.config import Section, load_yaml, resolve_config


def main(argv: list[str] | None = None) -> int:
    from flightsw.executive import Executive, add_stats_argument, load_executive_config
    from flightsw.vehicle import FlightApp

    ap = argparse.ArgumentParser(prog="python -m flightsw run", description=__doc__)
    ap.add_argument("--config", required=True, help="flight config (config/flight/NAME.yaml)")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the mission)")
    add_stats_argument(ap)
    a = ap.parse_args(argv)
    path = resolve_config(a.config, "flight")
    cfg = Section(load_yaml(path), path)
    binding = cfg.str("hal", choices=("sitl", "hardware"))
    if binding == "sitl":
        from flightsw.hal.config import load_sitl_config
        from flightsw.hal.sitl import SitlHal

        hal = SitlHal(load_sitl_config())
    else:
        from flightsw.hal.hardware import HardwareHal

        hal = HardwareHal()
    try:
        # build and warm up before connecting: a real-time server starts
        # stepping at HELLO (same order as flightsw/sitl.py)
        app = FlightApp(hal, cfg)
        app.warm_up()
        if binding == "sitl":
            hal.connect()
        exe = Executive(hal, load_executive_config())
        app.bind(exe)
        hal.arm()
        duration = a.duration if a.duration is not None else app.mission.duration_s
        exe.run(duration_s=duration, stats_json=a.stats_json)
    finally:
        hal.close()
    return 0
