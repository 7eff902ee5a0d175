"""Cost of one simulator step: the full SRC model against JSBSim, output off, side by side.

Usage::

    python benchmarks/sim_step.py [--json] [--seconds 60] [--repeats 7]
                                  [--jsbsim-python PYTHON] [--parts]

Ours: the ``default`` airframe trimmed level at 5000 m, 140 m/s, realistic
actuators, RK4 at 100 Hz (``dt = 0.01``), without turbulence and with
moderate Dryden turbulence. The airframe is unstable in pitch (short period
about +11 rad/s), so an open-loop run leaves the tables within a second: a
first, untimed pass flies the run closed by a full-state LQ regulator
(designed here on our own linearisation) and records the commands; the timed
pass replays those commands from the same reset and seed, which flies the
same trajectory bit for bit, so the timed loop is ``sim.step(u[i])`` and
nothing else, as JSBSim's is ``fdm.run()``. (Should a gust still throw the
regulated run out of the tables' flight envelope, alpha below the data's
-2 deg mostly, it is reset to the trim at that step in both passes, with the
next turbulence seed; resets are counted and not timed.)

JSBSim: the c172x model shipped with the ``jsbsim`` wheel, trimmed in cruise
at 5000 ft, in a fresh interpreter per run (``--jsbsim-python``, default this
interpreter, or the ``JSBSIM_PYTHON`` environment variable; jsbsim is not a
project dependency: ``pip install jsbsim``). Its output is disabled
(``fdm.disable_output()`` after loading: the c172x's own ``<output>`` writes
``JSBout172B.csv`` at 10 Hz otherwise; disabled, it only writes the header at
load), into a scratch directory, and the benchmark checks that not a byte was
written during the timed loop. Rows: at our 100 Hz step, without and with its Milspec Dryden
turbulence (``atmosphere/turb-type`` 3, severity 4, 30 kt at 20 ft), and at
its default 120 Hz. One extra row, "output on", is the configuration the
benchmark used to time (default 120 Hz with the CSV written into the timed
loop), for comparison only.

Both are CPU time (``time.process_time``) of the stepping loop, per simulated
second. The configurations are run interleaved, ``--repeats`` times each
(ours, then each JSBSim row, then ours again ...), so a change of the
machine's load hits all of them alike; the figures are the median over the
repeats with the spread (min-max), and the load average is printed before and
after. The ratio is the median of the per-repeat ratios of adjacent runs.

``--parts``: where a step of ours goes instead (no JSBSim): ``Simulator.step``,
its one compiled call without the dispatch, the dispatch itself and the share
of the aerodynamic tables in it, the four stages' aerodynamic build-ups, a
Dryden step; us per step, the best of ``--repeats`` (see :func:`parts`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from sim.aero.buildup import CLAMP_ALPHA, CLAMP_ALT, CLAMP_BETA, CLAMP_MACH

_JSB_SCRIPT = r"""
import json, os, sys, time
import jsbsim
seconds, dt, output, turb, outdir = (float(sys.argv[1]), float(sys.argv[2]),
                                     sys.argv[3] == "on", sys.argv[4] == "on", sys.argv[5])
fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
fdm.set_debug_level(0)
fdm.set_output_path(outdir)  # so the "output on" row writes into a scratch directory
fdm.load_model("c172x")
if not output:
    fdm.disable_output()
if dt > 0:
    fdm.set_dt(dt)
fdm["ic/h-sl-ft"] = 5000.0
fdm["ic/vc-kts"] = 100.0
fdm["ic/gamma-deg"] = 0.0
fdm["ic/psi-true-deg"] = 0.0
fdm.run_ic()
fdm["propulsion/set-running"] = -1
fdm["fcs/throttle-cmd-norm"] = 0.8
fdm["fcs/mixture-cmd-norm"] = 0.87
try:
    fdm["simulation/do_simple_trim"] = 1
except Exception:
    pass
if turb:
    fdm["atmosphere/turb-type"] = 3
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = 50.6
    fdm["atmosphere/turbulence/milspec/severity"] = 4
step = fdm.get_delta_t()
n = int(round(seconds / step))
for _ in range(200):
    fdm.run()
def sizes():
    return {f: os.path.getsize(os.path.join(outdir, f)) for f in sorted(os.listdir(outdir))}
before = sizes()
c0 = time.process_time(); w0 = time.perf_counter()
for _ in range(n):
    fdm.run()
c1 = time.process_time(); w1 = time.perf_counter()
print(json.dumps({"dt": step, "steps": n, "cpu_s": c1 - c0, "wall_s": w1 - w0,
                  "alt_ft": fdm["position/h-sl-ft"], "version": jsbsim.__version__,
                  "written_in_loop": {f: n - before.get(f, 0) for f, n in sizes().items()
                                      if n != before.get(f, 0)}}))
"""

#: the JSBSim rows: name -> (dt, 0 = its default; output on; turbulence on)
JSB_ROWS = {
    "jsbsim_100hz": (0.01, False, False),
    "jsbsim_100hz_turbulence": (0.01, False, True),
    "jsbsim_120hz": (0.0, False, False),
    "jsbsim_120hz_output_on": (0.0, True, False),
}


def _lq_gain(sim) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A stabilising full-state LQ gain on our own linearisation (per radian)."""
    from scipy.linalg import solve_continuous_are

    from sim.linearize import linearize

    tr = sim.default_trim()
    lin = linearize(sim.plant, tr)
    keep = [2, 3, 4, 5, 6, 7, 9, 10, 11]  # drop Xn, Ye, psi: neutral, not regulated
    A = lin.A[np.ix_(keep, keep)]
    B = lin.B_controls[keep] * np.array([180 / np.pi, 180 / np.pi, 180 / np.pi, 1.0])
    Q = np.diag([1e-2, 1e-2, 1e-2, 1e-2, 10, 10, 1, 1, 1])
    R = np.diag([10.0, 10.0, 10.0, 10.0])
    P = solve_continuous_are(A, B, Q, R)
    K = np.zeros((5, 12))  # command = u0 + K (x - x0); the flap column stays zero
    Kr = -np.linalg.solve(R, B.T @ P)  # (4, 9): rudder, elevon L, elevon R, throttle
    for i, row in zip((0, 1, 2, 4), Kr, strict=True):
        K[i, keep] = row
    return K, tr.x0.copy(), tr.u0.copy()


#: clamp bits of the flight condition leaving the tables (a surface beyond its table's
#: grid, e.g. the symmetric elevon below -15 deg, is the data's edge, not a departure)
_OFF_DATA = CLAMP_ALPHA | CLAMP_ALT | CLAMP_MACH | CLAMP_BETA


class OursRun:
    """A regulated run of ours, recorded once; :meth:`timed` replays it."""

    def __init__(self, seconds: float, turbulence: str):
        from sim.model import Simulator

        self.turbulence = turbulence
        self.sim = sim = Simulator("default", dt=0.01, turbulence=turbulence, seed=1)
        K, x0, u0 = _lq_gain(sim)
        n = int(round(seconds / sim.dt))
        self.u = np.empty((n, 5))
        self.reset_at = np.zeros(n, dtype=bool)
        sim.reset(seed=1)
        u = u0.copy()
        seed = 1
        for i in range(n):
            np.add(u0, K @ (sim.x - x0), out=u)
            self.u[i] = u
            sim.step(self.u[i])
            if sim.clamp_mask & _OFF_DATA:  # out of the tables: back to the trim (not timed), on
                seed += 1       # into another stretch of turbulence
                sim.reset(seed=seed)
                self.reset_at[i] = True
        self.final = sim.nav.copy()
        self.n = n
        self.dt = sim.dt

    def timed(self) -> dict:
        sim = self.sim
        sim.reset(seed=1)
        seed = 1
        u = self.u
        pc = time.process_time
        cpu = 0.0
        wall = 0.0
        i = 0
        cuts = sorted({int(k) + 1 for k in np.flatnonzero(self.reset_at)} | {self.n})
        for end in cuts:
            c0 = pc()
            w0 = time.perf_counter()
            step = sim.step
            while i < end:
                step(u[i])
                i += 1
            cpu += pc() - c0
            wall += time.perf_counter() - w0
            if self.reset_at[end - 1]:
                seed += 1
                sim.reset(seed=seed)
        if not np.array_equal(sim.nav, self.final):
            raise RuntimeError("the replay did not fly the recorded trajectory")
        return {"steps": self.n, "dt": self.dt, "cpu_s": cpu, "wall_s": wall,
                "resets": int(self.reset_at.sum())}


def bench_jsbsim(seconds: float, python: str, dt: float, output: bool, turb: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="jsbsim_out_") as d:
        try:
            out = subprocess.run([python, "-c", _JSB_SCRIPT, str(seconds), str(dt),
                                  "on" if output else "off", "on" if turb else "off", d],
                                 capture_output=True, text=True, timeout=600, check=True)
        except (subprocess.SubprocessError, OSError) as exc:
            return {"error": str(exc)[-500:]}
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if not line:
        return {"error": out.stderr[-500:]}
    r = json.loads(line[-1])
    # disable_output() still opens the CSV and writes its header at load: what
    # counts is that nothing is written during the timed loop
    if not output and r["written_in_loop"]:
        return {"error": f"output was not off: JSBSim wrote {r['written_in_loop']} bytes"}
    if output and not r["written_in_loop"]:
        return {"error": "output on, but JSBSim wrote nothing"}
    return r


def _has_jsbsim(python: str) -> str | None:
    """None when ``python`` imports jsbsim, else why not."""
    try:
        subprocess.run([python, "-c", "import jsbsim"], capture_output=True, check=True,
                       timeout=60)
    except (subprocess.SubprocessError, OSError):
        return f"{python} cannot import jsbsim (pip install jsbsim, or --jsbsim-python)"
    return None


def _summary(runs: list[dict], seconds: float) -> dict:
    ms = [r["cpu_s"] / seconds * 1e3 for r in runs]
    us = [r["cpu_s"] / r["steps"] * 1e6 for r in runs]
    med = statistics.median(ms)
    return {"cpu_ms_per_sim_s": med, "cpu_ms_per_sim_s_min": min(ms),
            "cpu_ms_per_sim_s_max": max(ms), "us_per_step": statistics.median(us),
            "realtime_factor": 1e3 / med, "dt": runs[0]["dt"], "steps": runs[0]["steps"],
            "wall_ms_per_sim_s": statistics.median(r["wall_s"] / seconds * 1e3 for r in runs),
            "repeats": len(runs)} | ({"resets": runs[0]["resets"]} if "resets" in runs[0]
                                     else {})


def parts(repeats: int = 7, n: int = 3000) -> dict:
    """Where a step of ours goes (``--parts``): us per step, the best of ``repeats``.

    ``step``: ``Simulator.step`` (no turbulence, the regulated run's commands
    replayed as in the comparison); ``kernel``: its one compiled
    call (``sim.model.sim_step``) from a compiled loop, i.e. without the
    dispatch; ``dispatch``: a compiled no-op taking the same arguments from
    Python (the type checks and unboxing of its arrays; the aerodynamic tables'
    two packed arrays, ``sim.aero.buildup.pack_tables``, ``dispatch_tables``);
    ``aero_x4``: the four RK4 stages' aerodynamic build-ups
    (``sim.aero.buildup.aero_fm``) from a compiled loop;
    ``turbulence``: one Dryden step (``DrydenTurbulence.step``). The rest of
    ``step`` is Python (stuck and turbulence checks, the hook, the time).
    """
    import numba

    from sim.aero.buildup import aero_fm
    from sim.model import FC_ALPHA, FC_ALT, FC_BETA, FC_MACH, FC_QBAR, FC_VT, Simulator, sim_step
    from sim.turbulence import DrydenTurbulence

    sim = Simulator("default", dt=0.01)
    sim.reset()
    u = np.ascontiguousarray(sim.default_trim().u0, dtype=float)
    ws0 = sim._ws.copy()
    ab0 = sim._ab.copy()
    p = sim.plant
    args = (sim._ws, sim._ab, p.params, p.tab_f, p.tab_i, sim._n, sim.quat, sim.force_input,
            sim.dt, 0.0, sim._idle)

    @numba.njit
    def kernel_loop(m, u, ws, ab, pp, tf, ti, nx, quat, force, dt, t, idle, ws0, ab0):
        for _ in range(m):
            ws[:] = ws0
            ab[:] = ab0
            sim_step(u, ws, ab, pp, tf, ti, nx, quat, force, dt, t, idle)

    @numba.njit
    def copy_loop(m, ws, ab, ws0, ab0):
        for _ in range(m):
            ws[:] = ws0
            ab[:] = ab0

    @numba.njit
    def noop(u, ws, ab, pp, tf, ti, nx, quat, force, dt, t, idle):
        return 0

    @numba.njit
    def noop_tables(tf, ti):
        return 0

    fc = sim._fc
    a = (fc[FC_ALPHA], fc[FC_BETA], fc[FC_VT], fc[FC_MACH], fc[FC_ALT])
    surf = sim._surf.copy()

    @numba.njit
    def aero_loop(m, tabs, geom, al, be, vt, mach, alt, surf, qbar, out, comp, coef, fa):
        for i in range(m):
            for _ in range(4):
                aero_fm(tabs, geom, al + 1e-9 * i, be, vt, mach, alt, surf, 0.0, 0.0, 0.0, qbar,
                        out, comp, coef, fa)

    out6, comp, coef = np.zeros(6), np.zeros((6, 5)), np.zeros(6)
    turb = DrydenTurbulence("moderate", 1, 0.01)
    pc = time.perf_counter

    def best(f) -> float:
        f(10)
        ts = []
        for _ in range(repeats):
            t0 = pc()
            f(n)
            ts.append((pc() - t0) / n * 1e6)
        return min(ts)

    run = OursRun(n * 0.01, "none")  # the regulated commands: the step flies near its trim

    def steps(m):
        run.sim.reset(seed=1)
        step = run.sim.step
        for i in range(m):
            step(run.u[i])

    def py_loop(f):
        def g(m):
            for _ in range(m):
                f()
        return g

    res = {"step": best(steps),
           "kernel": best(lambda m: kernel_loop(m, u, *args, ws0, ab0))
           - best(lambda m: copy_loop(m, sim._ws, sim._ab, ws0, ab0)),
           "dispatch": best(py_loop(lambda: noop(u, *args))),
           "dispatch_tables": best(py_loop(lambda: noop_tables(p.tab_f, p.tab_i))),
           "aero_x4": best(lambda m: aero_loop(m, p.tabs, p.geom, *a, surf, fc[FC_QBAR], out6,
                                                comp, coef, p.fa)),
           "turbulence": best(py_loop(lambda: turb.step(5000.0, 140.0)))}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=7, help="runs of each configuration")
    ap.add_argument("--jsbsim-python", default=os.environ.get("JSBSIM_PYTHON", sys.executable))
    ap.add_argument("--parts", action="store_true",
                    help="where a step of ours goes (us per step, best of --repeats); no JSBSim")
    a = ap.parse_args(argv)
    if not (a.seconds > 0 and a.repeats >= 1):
        ap.error("--seconds must be > 0 and --repeats >= 1")
    if a.parts:
        load0 = os.getloadavg()
        r = parts(a.repeats)
        if a.json:
            print(json.dumps({"parts_us_per_step": r, "loadavg": load0}, indent=1))
        else:
            print(f"us per step, best of {a.repeats}; load average "
                  f"{' '.join(f'{x:.2f}' for x in load0)} ({os.cpu_count()} CPUs)")
            for k, v in r.items():
                print(f"  {k:16s} {v:7.2f}")
        return 0
    load0 = os.getloadavg()
    ours = {"ours_none": OursRun(a.seconds, "none"),
            "ours_moderate": OursRun(a.seconds, "moderate")}
    for o in ours.values():  # warm-up: caches, not compilation (that is cached on disk)
        o.timed()
    no_jsb = _has_jsbsim(a.jsbsim_python)
    runs: dict[str, list[dict]] = {k: [] for k in list(ours) + list(JSB_ROWS)}
    errors: dict[str, str] = {}
    for _ in range(a.repeats):
        for k, o in ours.items():
            runs[k].append(o.timed())
        if no_jsb:
            continue
        for k, (dt, output, turb) in JSB_ROWS.items():
            if k in errors:
                continue
            r = bench_jsbsim(a.seconds, a.jsbsim_python, dt, output, turb)
            if "error" in r:
                errors[k] = r["error"]
            else:
                runs[k].append(r)
    load1 = os.getloadavg()
    res: dict = {"seconds": a.seconds, "repeats": a.repeats, "cpus": os.cpu_count(),
                 "loadavg_before": [round(x, 2) for x in load0],
                 "loadavg_after": [round(x, 2) for x in load1]}
    for k, rs in runs.items():
        if rs:
            res[k] = _summary(rs, a.seconds)
    if rs := runs.get("jsbsim_100hz"):
        res["jsbsim_version"] = rs[0]["version"]
        for ok, jk in (("ours_none", "jsbsim_100hz"), ("ours_moderate", "jsbsim_100hz_turbulence"),
                       ("ours_none", "jsbsim_120hz")):
            if runs[jk]:
                ratios = [o["cpu_s"] / j["cpu_s"] for o, j in zip(runs[ok], runs[jk],
                                                                  strict=False)]
                res[f"ratio_{ok}_vs_{jk}"] = {"median": statistics.median(ratios),
                                              "min": min(ratios), "max": max(ratios)}
    # the keys the README has always read: ours in moderate turbulence
    m = res["ours_moderate"]
    res["us_per_step"] = m["us_per_step"]
    res["step_s"] = m["us_per_step"] * 1e-6
    res["realtime_factor"] = m["realtime_factor"]
    res["cpu_ms_per_sim_s"] = m["cpu_ms_per_sim_s"]
    if no_jsb:
        res["jsbsim_error"] = no_jsb
    if errors:
        res["jsbsim_errors"] = errors
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"{a.repeats} interleaved repeats of {a.seconds:g} simulated s; load average "
          f"{' '.join(f'{x:.2f}' for x in load0)} before, "
          f"{' '.join(f'{x:.2f}' for x in load1)} after ({os.cpu_count()} CPUs)")
    print(f"{'configuration':44s} {'us/step':>8s} {'ms CPU/sim s (min-max)':>24s} {'x RT':>6s}")
    names = {"ours_none": "SRC default, no turbulence, 100 Hz RK4",
             "ours_moderate": "SRC default, moderate Dryden, 100 Hz RK4",
             "jsbsim_100hz": "JSBSim c172x, output off, 100 Hz",
             "jsbsim_100hz_turbulence": "JSBSim c172x, output off, Milspec, 100 Hz",
             "jsbsim_120hz": "JSBSim c172x, output off, 120 Hz",
             "jsbsim_120hz_output_on": "JSBSim c172x, CSV output ON, 120 Hz (old)"}
    for k, label in names.items():
        if k in res:
            r = res[k]
            print(f"{label:44s} {r['us_per_step']:8.1f} {r['cpu_ms_per_sim_s']:9.2f} "
                  f"({r['cpu_ms_per_sim_s_min']:.2f}-{r['cpu_ms_per_sim_s_max']:.2f})"
                  f"{'':>4s} {r['realtime_factor']:6.0f}")
    for k, v in res.items():
        if k.startswith("ratio_"):
            print(f"{k[6:]}: {v['median']:.2f} ({v['min']:.2f}-{v['max']:.2f})")
    if no_jsb:
        print(f"JSBSim: {no_jsb}")
    for k, e in errors.items():
        print(f"{k}: {e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
