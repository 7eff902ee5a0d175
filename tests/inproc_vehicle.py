"""The vehicle application on the in-process HAL, started at the scenario's trim: the
shared set-up of tests that fly the real tick path without a second process."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def inproc_vehicle(weights: str | None = None, scenario: str = "hold", turbulence: str = "none",
                   seed: int = 0, log_dir: Path | None = None) -> tuple[Any, Any, Any, Any]:
    """``(app, exe, hal, sim)``: the scenario's airframe, mission and schedule (with
    ``weights``, default the scenario's ``lq-alloc`` set), the simulator reset to the
    mission's start trim, the executive bound; not engaged."""
    from flightsw.executive import Executive, load_executive_config
    from flightsw.hal.config import load_sitl_config
    from flightsw.hal.inproc import InprocHal
    from flightsw.scenario import load_scenario, schedule_for, start_state
    from flightsw.vehicle import FlightApp, VehicleSpec
    from sim.model import Simulator
    from src_common.config import load_airframe

    scn = load_scenario(scenario)
    af = load_airframe(scn.airframe)
    w = weights or scn.weights["lq-alloc"]
    sched = schedule_for(af, "lq-alloc", w, scn.schedule_alts, scn.schedule_machs, scn.dt,
                         "realistic")
    spec = VehicleSpec(airframe=scn.airframe, weights=w, schedule_alts=tuple(scn.schedule_alts),
                       schedule_machs=tuple(scn.schedule_machs), mission=scn.mission)
    sim = Simulator(af, dt=scn.dt, turbulence=turbulence, seed=seed)
    hal = InprocHal(sim, load_sitl_config().limits)
    app = FlightApp(hal, spec, schedule=sched, log_dir=log_dir)
    tr, xs = start_state(af, sched, app.mission)
    sim.reset(x0=xs, u0=tr.u0, thrust0=tr.thrust)
    hal.sync()
    exe = Executive(hal, load_executive_config())
    app.bind(exe)
    return app, exe, hal, sim
