"""The flight application: the vehicle's tasks and their wiring over a HAL.

One application flies the in-process scenarios, SITL and the hardware: the
launchers (``flightsw sitl``, ``flightsw run``, ``flightsw scenario``) only
build a HAL and start it. Tasks, in the control chain's order: nav input,
guidance, controller, allocator, actuator output; then telemetry and health at
their own rates (``config/executive.yaml``).
"""

from __future__ import annotations

import numpy as np

from sim.config import Section
from sim.state import N_NAV, NAV_ACT, NAV_ALT, NAV_MACH, NAV_T, NAV_THRUST, NAV_X


def load_executive_rate() -> float:
    """The executive's base rate (Hz): the control chain runs at it."""
    from flightsw.executive import load_executive_config

    return load_executive_config().base_rate_hz


class FlightApp:
    """The control chain and telemetry as executive tasks over a HAL."""

    def __init__(self, hal, cfg: Section, mission: str | None = None, log_s: float = 3600.0):
        from flightsw.control.chain import ControlChain, trim_feedforward_for
        from flightsw.guidance import load_mission
        from flightsw.scenario import schedule_for
        from sim.config import load_airframe

        self.hal = hal
        self.af = load_airframe(cfg.str("airframe", "default"))
        self.arch = cfg.str("arch", "lq-alloc", choices=("lq-alloc", "thesis-pinv"))
        sch = cfg.section("schedule")
        self.dt = 1.0 / load_executive_rate()
        self.sched = schedule_for(self.af, self.arch, cfg.str("weights", "ours"),
                                  sch.data.get("alt_m", [5000.0]), sch.data.get("mach", [0.45]),
                                  self.dt, cfg.str("actuators", "realistic"))
        self.mission = load_mission(mission or cfg.str("mission", "default"))
        self.chain = ControlChain(self.af, self.sched, self.mission,
                                  trim_feedforward_for(self.arch))
        self.nav = np.zeros(N_NAV)
        self.t0 = 0.0
        self.nav_t0 = 0.0
        self.started = False
        # Mission time = the nav's own time stamp (simulated time since the
        # simulator's start, where the mission starts) when the world is a
        # simulation running on a wall clock (real-time SITL): the server
        # starts stepping at HELLO, before our first tick, and drops the steps
        # it could not make in time (a paused host), which stops the world's
        # clock; guidance must follow that clock rather than run ahead on the
        # wall clock. Lockstep and hardware: HAL time from the first tick.
        # (decided at the first tick: the HAL learns its mode from the server)
        self.mission_clock_nav = False
        self.log_hz = cfg.float("telemetry_log_hz", 20.0, positive=True)
        n = int(log_s * self.log_hz) + 2
        self.log = {"t": np.zeros(n), "x": np.zeros((n, 12)), "ref": np.zeros((n, 12)),
                    "surfaces": np.zeros((n, 4)), "thrust": np.zeros(n), "u": np.zeros((n, 5))}
        self.n_log = 0

    def warm_up(self, ticks: int = 200) -> None:
        """Exercise a throwaway copy of the chain (lazy imports, compiled-code
        caches) so the first real ticks do not pay for it; the flight's own
        chain is untouched."""
        from flightsw.control.chain import ControlChain, trim_feedforward_for

        chain = ControlChain(self.af, self.sched, self.mission, trim_feedforward_for(self.arch))
        nav = np.zeros(N_NAV)
        start = self.mission.start
        nav[NAV_ALT] = start["altitude_m"]
        nav[NAV_MACH] = 0.45
        nav[NAV_X][3] = self.mission.airspeed
        nav[NAV_X][2] = -start["altitude_m"]
        chain.reset(np.zeros(5))
        for k in range(ticks):
            chain.guide(k * self.dt)
            chain.compute(nav)
            chain.allocate(self.dt)

    def on_reset(self) -> None:
        """The simulator was reset (or the link re-established as a new session):
        re-initialise the chain from the next nav sample, mission time from there."""
        self.started = False

    # -- tasks (each takes the HAL time)
    def nav_input(self, t: float) -> None:
        self.nav[:] = self.hal.read_nav()
        if not self.started:
            act = self.nav[NAV_ACT]  # rudder, eL, eR, flap, throttle state
            self.chain.reset(np.asarray(act, float))
            self.t0 = t
            self.mission_clock_nav = bool(getattr(self.hal, "world_time_from_nav", False)
                                          and not self.hal.lockstep)
            self.started = True

    def guidance_task(self, t: float) -> None:
        if self.mission_clock_nav:
            self.chain.guide(float(self.nav[NAV_T]) - self.nav_t0)
        else:
            self.chain.guide(t - self.t0)

    def controller(self, t: float) -> None:
        self.chain.compute(self.nav)

    def allocator(self, t: float) -> None:
        self.chain.allocate(self.dt)

    def actuator_output(self, t: float) -> None:
        self.hal.write_actuators(self.chain.output)

    def telemetry(self, t: float) -> None:
        k = self.n_log
        L = self.log
        if k >= L["t"].size:
            return
        nav = self.nav
        L["t"][k] = t - self.t0
        L["x"][k] = nav[NAV_X]
        L["ref"][k] = self.chain.x_ref
        L["surfaces"][k] = nav[NAV_ACT][:4]
        L["thrust"][k] = nav[NAV_THRUST]
        L["u"][k] = self.chain.output
        self.n_log = k + 1

    def health_report(self, t: float) -> None:
        pass

    def bind(self, exe) -> None:
        exe.bind("nav_input", self.nav_input, reset=self.on_reset)
        exe.bind("guidance", self.guidance_task)
        exe.bind("controller", self.controller)
        exe.bind("allocator", self.allocator)
        exe.bind("actuator_output", self.actuator_output)
        exe.bind("telemetry", self.telemetry)
        exe.bind("health_report", self.health_report)

    def trimmed_log(self) -> dict:
        return {k: v[: self.n_log] for k, v in self.log.items()}


def summarise(log: dict, af) -> dict:
    """Flight summary from the telemetry log (rates sampled at the telemetry rate)."""
    x, ref = log["x"], log["ref"]
    alt_err = -(x[:, 2] - ref[:, 2])
    horiz = np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])
    s = log["surfaces"][:, :3]
    act = af.actuators
    lim = np.array([act.rudder_limit_rad, act.elevon_limit_rad, act.elevon_limit_rad])
    return {
        "duration_s": float(log["t"][-1]) if log["t"].size else 0.0,
        "max_alt_error_m": float(np.max(np.abs(alt_err))),
        "mean_abs_alt_error_m": float(np.mean(np.abs(alt_err))),
        "rms_alt_error_m": float(np.sqrt(np.mean(alt_err**2))),
        "max_path_error_m": float(np.max(horiz)),
        "max_thrust_N": float(np.max(log["thrust"])),
        "max_surface_deg": float(np.max(np.abs(s)) * 180 / np.pi),
        "limit_violations": int(np.count_nonzero((np.abs(s) > lim + 1e-9).any(axis=1))),
        "final_alt_m": float(-x[-1, 2]),
    }
