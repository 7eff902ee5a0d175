"""Monte Carlo campaigns (issue 13): the file's errors, the draws, a campaign on Ray.

One local Ray cluster (2 CPUs) for the module. The campaign flies two dozen
1-second holds: the figures are not the point, the machinery is (the same
seed gives the same records and the same report, a run replays alone).
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import textwrap

import numpy as np
import pytest
from scipy.stats import truncnorm

from flightsw.campaign.executor import RUNS_FILE, read_runs, run_campaign
from flightsw.campaign.report import build_report, write_report
from flightsw.campaign.run import fly_run
from flightsw.campaign.sampling import sample
from flightsw.campaign.spec import load_campaign
from flightsw.hal.inproc import InprocHal
from src_common.config import ConfigError
from src_common.state import N_NAV, NAV_ALT, NAV_T, NAV_X

GOOD = """\
kind: campaign
name: test
seed: 7
runs: 24
parameters:
  scenario: hold
  duration_s: 1.0
  turbulence.level: moderate
  factors.cm_alpha: {dist: uniform, low: 0.8, high: 1.3}
  factors.elevon_power: {dist: truncnormal, mean: 1.0, sigma: 0.1, low: 0.8, high: 1.2}
  nav.noise.attitude_deg: {dist: uniform, low: 0.0, high: 0.05}
  nav.delay_s: {dist: choice, values: [0.0, 0.01]}
  arch: {dist: grid, values: [lq-alloc, thesis-pinv]}
criteria:
  departed: {equals: false}
  max_alt_error_m: {max: 1.0}
report: {worst: 3, rank_by: max_alt_error_m, group_by: [arch]}
"""


def _write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


# ---------------------------------------------------------------------- the file


@pytest.mark.parametrize("edit, key, words", [
    (("factors.cm_alpha: {dist: uniform", "factors.cm_alfa: {dist: uniform"),
     "parameters.factors.cm_alfa", "did you mean factors.cm_alpha"),
    (("dist: uniform, low: 0.8, high: 1.3", "dist: uniform, low: 1.3, high: 0.8"),
     "parameters.factors.cm_alpha.high", "must be > low"),
    (("dist: uniform, low: 0.8, high: 1.3", "dist: uniform, low: -0.5, high: 1.3"),
     "parameters.factors.cm_alpha", "must be > 0"),
    (("dist: uniform, low: 0.8, high: 1.3", "dist: normal, mean: 1.0, sigma: 0.1"),
     "parameters.factors.cm_alpha.dist", "use truncnormal"),
    (("dist: uniform, low: 0.8, high: 1.3", "dist: gaussian, mean: 1.0"),
     "parameters.factors.cm_alpha.dist", "unknown distribution 'gaussian'"),
    (("dist: uniform, low: 0.8, high: 1.3", "dist: uniform, low: 0.8"),
     "parameters.factors.cm_alpha.high", "missing argument of uniform"),
    (("turbulence.level: moderate", "turbulence.level: {dist: uniform, low: 0, high: 1}"),
     "parameters.turbulence.level.dist", "a string"),
    (("turbulence.level: moderate", "turbulence.level: gale"),
     "parameters.turbulence.level", "must be one of"),
    (("scenario: hold", "scenario: nowhere"), "parameters.scenario", "no such scenarios"),
    (("max_alt_error_m: {max: 1.0}", "max_alt_err: {max: 1.0}"),
     "criteria.max_alt_err", "unknown metric"),
    (("max_alt_error_m: {max: 1.0}", "max_alt_error_m: {below: 1.0}"),
     "criteria.max_alt_error_m", "op one of"),
    (("runs: 24", "runs: 23"), "runs", "multiple of 2"),
    (("seed: 7", "seed: seven"), "seed", "expected an integer"),
    (("group_by: [arch]", "group_by: [weights]"), "report.group_by", "not a parameter"),
    (("  scenario: hold", "  scenario: hold\n  stuck.surface: rudder"),
     "parameters.stuck.surface", "only lq-alloc"),
    (("  scenario: hold", "  scenario: hold\n  wind.speed_mps: 5.0"),
     "parameters.wind.from_deg", "go together"),
])
def test_loader_errors_name_the_file_and_the_key(tmp_path, edit, key, words):
    assert edit[0] in GOOD
    p = _write(tmp_path, GOOD.replace(edit[0], edit[1]))
    with pytest.raises(ConfigError) as e:
        load_campaign(str(p))
    assert e.value.path == str(p) and e.value.key == key
    assert words in str(e.value)
    assert "\n" not in str(e.value)


def test_shipped_campaigns_load():
    for name in ("default", "default-thesis", "smoke", "turbulence-sweep"):
        c = load_campaign(name)
        assert c.runs >= 24 and c.criteria
    assert load_campaign("turbulence-sweep").grid_size == 24


def test_a_campaign_that_extends_another_flies_its_runs_paired(tmp_path):
    base = _write(tmp_path, GOOD, "base.yaml")
    child = _write(tmp_path, f"""\
        kind: campaign
        name: child
        extends: {base}
        runs: 12
        parameters:
          arch: thesis-force
          nav.delay_s: null
          factors.cm_q: {{dist: uniform, low: 0.9, high: 1.1}}
        criteria:
          max_alt_error_m: {{max: 5.0}}
        """, "child.yaml")
    b, c = load_campaign(str(base)), load_campaign(str(child))
    assert (c.name, c.runs, c.seed, c.grid_size) == ("child", 12, 7, 1)
    assert "nav.delay_s" not in c.parameters and "factors.cm_q" in c.parameters
    assert {(k.metric, k.value) for k in c.criteria} == {("departed", False),
                                                         ("max_alt_error_m", 5.0)}
    # run i of the child has run i's draws of the base, but for what it changed
    for i in range(c.runs):
        sb, sc = sample(b, i), sample(c, i)
        assert sc.pop("arch") == "thesis-force" and 0.9 <= sc.pop("factors.cm_q") <= 1.1
        sb.pop("arch")
        sb.pop("nav.delay_s")
        assert sc == sb
    # the base's content is part of the child's digest (--resume refuses an edit of either)
    d0 = c.digest
    base.write_text(GOOD.replace("high: 1.3", "high: 1.25"), encoding="utf-8")
    assert load_campaign(str(child)).digest != d0
    # the base's own errors name the base file; a cycle and a missing base name the child
    base.write_text(GOOD.replace("seed: 7", "seed: seven"), encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        load_campaign(str(child))
    assert (e.value.path, e.value.key) == (str(base), "seed")
    base.write_text(GOOD.replace("kind: campaign", f"kind: campaign\nextends: {child}"),
                    encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        load_campaign(str(child))
    assert e.value.key == "extends" and "cycle" in str(e.value)
    nowhere = _write(tmp_path, "kind: campaign\nname: x\nextends: nowhere\n", "nowhere.yaml")
    with pytest.raises(ConfigError) as e:
        load_campaign(str(nowhere))
    assert (e.value.path, e.value.key) == (str(nowhere), "extends")


# ------------------------------------------------------------------------ draws


def test_draws_are_reproducible_per_run_and_per_parameter(tmp_path):
    c = load_campaign(str(_write(tmp_path, GOOD)))
    batch = [sample(c, i) for i in range(c.runs)]
    # run i alone, in any order, from a fresh load: the same draws
    c2 = load_campaign(str(_write(tmp_path, GOOD, "again.yaml")))
    assert [sample(c2, i) for i in reversed(range(c.runs))][::-1] == batch
    # another seed: other draws
    c3 = load_campaign(str(_write(tmp_path, GOOD.replace("seed: 7", "seed: 8"), "s8.yaml")))
    assert sample(c3, 0)["factors.cm_alpha"] != batch[0]["factors.cm_alpha"]
    # a new parameter leaves the others' draws as they were
    c4 = load_campaign(str(_write(tmp_path, GOOD.replace(
        "  scenario: hold", "  scenario: hold\n  factors.cm_q: {dist: uniform, low: 0.9, "
        "high: 1.1}"), "more.yaml")))
    for i in range(c.runs):
        s4 = sample(c4, i)
        assert 0.9 <= s4.pop("factors.cm_q") <= 1.1
        assert s4 == batch[i]
    # grid: the last grid parameter fastest, every value in turn
    assert [b["arch"] for b in batch[:4]] == ["lq-alloc", "thesis-pinv"] * 2
    # seeds drawn per run, all different
    assert len({b["turbulence.seed"] for b in batch}) == c.runs
    with pytest.raises(IndexError):
        sample(c, c.runs)


def test_draws_follow_their_distributions(tmp_path):
    text = GOOD.replace("runs: 24", "runs: 3000")
    c = load_campaign(str(_write(tmp_path, text)))
    s = [sample(c, i) for i in range(c.runs)]
    u = np.array([x["factors.cm_alpha"] for x in s])
    t = np.array([x["factors.elevon_power"] for x in s])
    assert u.min() >= 0.8 and u.max() <= 1.3
    assert u.mean() == pytest.approx(1.05, abs=0.01)  # (0.8 + 1.3) / 2; sd/sqrt(n) = 0.0026
    assert t.min() >= 0.8 and t.max() <= 1.2
    ref = truncnorm(-2.0, 2.0, loc=1.0, scale=0.1)  # independent: scipy's truncated normal
    assert t.std() == pytest.approx(ref.std(), rel=0.05)
    assert np.mean([x["nav.delay_s"] == 0.0 for x in s]) == pytest.approx(0.5, abs=0.03)


# ------------------------------------------------------------- nav noise and delay


class _FakeSim:
    """Nav = a ramp in time, so a delay shows as an exact time offset."""

    dt = 0.01

    def __init__(self):
        self.t = 0.0
        self.nav = np.zeros(N_NAV)
        self.nav[NAV_ALT] = 5000.0
        self.nav[NAV_X.start + 2] = -5000.0

    def step(self, u):
        self.t += self.dt
        self.nav[NAV_T] = self.t
        self.nav[NAV_X.start] = 140.0 * self.t


def test_inproc_hal_nav_delay_is_whole_steps_and_noise_is_seeded():
    sim = _FakeSim()
    hal = InprocHal(sim, nav_delay_s=0.03)
    assert hal.nav_delay_steps == 3
    seen = []
    for k in range(1, 11):
        hal.sleep_until(k * 0.01)
        seen.append(hal.read_nav()[NAV_T])
    # the first sample repeats until the delayed ones exist, then 3 steps behind
    assert seen[:3] == [0.0, 0.0, 0.0]
    assert seen[3:] == pytest.approx([0.01 * (k - 3) for k in range(4, 11)])

    def noisy(seed):
        s = _FakeSim()
        h = InprocHal(s, nav_noise={"position_m": 2.0, "attitude_deg": 0.5}, noise_seed=seed)
        out = []
        for k in range(1, 2001):
            h.sleep_until(k * 0.01)
            n = h.read_nav().copy()
            out.append(n - s.nav)
        return np.array(out)

    a, b, c = noisy(1), noisy(1), noisy(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a[:, NAV_X.start].std() == pytest.approx(2.0, rel=0.1)
    assert a[:, NAV_X.start + 6].std() == pytest.approx(0.5 * math.pi / 180, rel=0.1)
    np.testing.assert_array_equal(a[:, NAV_ALT], -a[:, NAV_X.start + 2])  # one altitude
    assert np.all(a[:, NAV_T] == 0.0)  # the time stamp is not noised


def _nav_noise(seed, n=20000, **kw):
    s = _FakeSim()
    h = InprocHal(s, nav_noise={"position_m": 2.0, "attitude_deg": 0.5, "rate_deg_s": 0.1},
                  noise_seed=seed, **kw)
    out = []
    for k in range(1, n + 1):
        h.sleep_until(k * 0.01)
        out.append(h.read_nav() - s.nav)
    return np.array(out)


def test_correlated_nav_noise_is_gauss_markov_of_the_same_sigma():
    white = _nav_noise(3, 3000)
    # naming no channel, or a channel without noise, leaves the white noise as it was
    assert np.array_equal(_nav_noise(3, 3000, nav_noise_tau_s={}), white)
    assert np.array_equal(_nav_noise(3, 3000, nav_noise_tau_s={"alpha_deg": 2.0}), white)
    tau = 0.5
    gm = _nav_noise(3, nav_noise_tau_s={"attitude_deg": tau, "position_m": tau})
    x = NAV_X.start
    # the channels left white are the white ones, draw for draw
    np.testing.assert_array_equal(gm[:3000, x + 9], white[:, x + 9])
    a = math.exp(-0.01 / tau)  # analytic lag-1 autocorrelation of the discrete process
    for i, sigma in ((x, 2.0), (x + 6, 0.5 * math.pi / 180)):
        v = gm[:, i]
        # 20000 samples, 50 per correlation time: ~400 independent ones, so sigma
        # within 12 % (3.4 standard errors); the seed is fixed
        assert v.std() == pytest.approx(sigma, rel=0.12)
        assert np.corrcoef(v[:-1], v[1:])[0, 1] == pytest.approx(a, abs=0.01)
        assert np.corrcoef(v[:-50], v[50:])[0, 1] == pytest.approx(a ** 50, abs=0.12)
    w = white[:, x + 6]
    assert abs(np.corrcoef(w[:-1], w[1:])[0, 1]) < 0.06  # white stays uncorrelated
    np.testing.assert_array_equal(gm[:, NAV_ALT], -gm[:, x + 2])  # one altitude still
    for bad, words in (({"heading_deg": 1.0}, "unknown channel 'heading_deg'"),
                       ({"position_m": -1.0}, "finite time >= 0 s")):
        with pytest.raises(ValueError, match=words):
            InprocHal(_FakeSim(), nav_noise={"position_m": 1.0}, nav_noise_tau_s=bad)


# -------------------------------------------------------------------- on Ray


@pytest.fixture(scope="module")
def ray_cluster():
    import ray  # the campaign extra (pyproject): the test suite installs it

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def flown(ray_cluster, tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    path = _write(d, GOOD)
    camp = load_campaign(str(path))
    # one run here first: on a fresh checkout it compiles the numba kernels into their
    # on-disk cache, so that the two Ray workers load them instead of each compiling
    # them (a minute of CPU each, beside the other pytest worker)
    fly_run(camp, 0)
    out = d / "out"
    res = run_campaign(camp, out, resume=False, say=lambda s: None)
    return camp, path, out, res


def test_a_campaign_on_ray_streams_every_run_and_reports(flown):
    camp, path, out, res = flown
    assert res["stopped_by"] is None and len(res["flown"]) == camp.runs
    recs = read_runs(out)
    assert sorted(recs) == list(range(camp.runs))
    # two workers flew it
    assert len({r["host"] for r in recs.values()}) == 2
    rep = write_report(camp, recs, out, str(path))
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk == rep
    assert rep["runs"] == camp.runs and rep["complete"]
    assert rep["succeeded"] + rep["failed"] == camp.runs
    assert rep["success_rate"] == pytest.approx(rep["succeeded"] / camp.runs)
    # a 1 s hold does not depart, and the tight altitude criterion fails some runs
    assert rep["metrics"]["departed"]["true_fraction"] == 0.0
    assert 0 < rep["failed"] < camp.runs
    alt = sorted(r["metrics"]["max_alt_error_m"] for r in recs.values())
    assert rep["metrics"]["max_alt_error_m"]["max"] == pytest.approx(alt[-1])
    assert rep["metrics"]["max_alt_error_m"]["p50"] == pytest.approx(np.percentile(alt, 50))
    assert rep["failed"] == sum(a > 1.0 for a in alt)
    w = rep["worst"][0]
    assert w["metrics"]["max_alt_error_m"] == pytest.approx(alt[-1])
    assert w["replay"].endswith(f"campaign {path} --replay {w['index']} --out {out}")
    assert [g["arch"] for g in rep["groups"]] == ["lq-alloc", "thesis-pinv"]
    assert set(rep["sensitivity"]["parameters"]) == {
        "factors.cm_alpha", "factors.elevon_power", "nav.noise.attitude_deg", "nav.delay_s"}
    assert (out / "report.md").read_text().count("--replay") == 3


def test_the_same_seed_gives_the_same_report_when_resumed(flown, tmp_path):
    camp, path, out, res = flown
    first = build_report(camp, read_runs(out), str(path), "X")
    # an interrupted campaign: half of the runs kept (every other one, so both
    # workers and both grid values are in each half), the rest flown again
    part = tmp_path / "part"
    part.mkdir()
    shutil.copy(out / "campaign.json", part / "campaign.json")
    lines = (out / RUNS_FILE).read_text().splitlines()
    kept = [ln for ln in lines if json.loads(ln)["index"] % 2 == 0]
    # and run 1 lost with its worker (as a Ctrl-C reaching the workers leaves it): not
    # flown, so the resume flies it again
    lost = {**json.loads(next(ln for ln in lines if json.loads(ln)["index"] == 1)),
            "metrics": {}, "passed": False, "error": "worker: NodeDiedError",
            "failures": ["error: worker: NodeDiedError"], "wall_s": None, "host": None}
    kept.append(json.dumps(lost))
    (part / RUNS_FILE).write_text("\n".join(kept) + "\n" + kept[-1][:20])  # a torn last line
    res2 = run_campaign(camp, part, resume=True, say=lambda s: None)
    assert sorted(res2["flown"]) == list(range(1, camp.runs, 2))
    second = build_report(camp, read_runs(part), str(path), "X")
    assert second == first
    a, b = read_runs(out), read_runs(part)
    assert all(a[i]["metrics"] == b[i]["metrics"] and a[i]["params"] == b[i]["params"]
               for i in range(camp.runs))


def test_the_worst_run_replays_alone_to_the_same_metrics(flown, capsys):
    from flightsw.campaign.cli import main

    camp, path, out, res = flown
    rep = build_report(camp, read_runs(out), str(path), str(out))
    idx = rep["worst"][0]["index"]
    assert main([str(path), "--out", str(out), "--replay", str(idx)]) == 0
    err = capsys.readouterr().err
    assert f"replay of run {idx}: metrics equal to the stored run" in err
    # and through the function, record for record
    rec = fly_run(camp, idx)
    assert json.loads(json.dumps(rec["metrics"])) == read_runs(out)[idx]["metrics"]


def test_without_ray_the_command_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    from flightsw.cli import main
    from flightsw.launch import EXIT_UNAVAILABLE

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    p = _write(tmp_path, GOOD)
    assert main(["campaign", str(p), "--out", str(tmp_path / "o")]) == EXIT_UNAVAILABLE
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "pip install" in err and "ray" in err


def test_a_ray_that_fails_to_import_is_not_called_missing(tmp_path, monkeypatch, capsys):
    import builtins

    from flightsw.cli import main
    from flightsw.launch import EXIT_UNAVAILABLE

    real = builtins.__import__

    def broken(name, *a, **kw):
        if name == "ray":
            raise ImportError("libray.so: cannot open shared object file")
        return real(name, *a, **kw)

    monkeypatch.delitem(sys.modules, "ray", raising=False)
    monkeypatch.setattr(builtins, "__import__", broken)
    p = _write(tmp_path, GOOD)
    assert main(["campaign", str(p), "--out", str(tmp_path / "o")]) == EXIT_UNAVAILABLE
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "installed but cannot be imported" in err
    assert "libray.so" in err


def test_a_bad_campaign_file_is_one_line_and_exit_2(tmp_path, capsys):
    from flightsw.cli import main

    p = _write(tmp_path, GOOD.replace("runs: 24", "runs: 0"))
    assert main(["campaign", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(p) in err and "'runs'" in err


def test_a_faster_servo_is_not_a_rate_limit_violation():
    """The actuator_rate factor makes the flown servo faster or slower than the
    nominal airframe's: its surfaces are judged against the servo that flew."""
    from flightsw.scenario import leg_metrics
    from src_common.config import load_airframe

    af = load_airframe("default")
    rate = af.actuators.rate_limit_rad_s
    dt = 0.01
    n = int(0.8 * af.actuators.elevon_limit_rad / (1.05 * rate * dt))  # inside its stops
    assert n > 5
    t = np.arange(n) * dt
    surf = np.zeros((n, 4))
    surf[:, 1] = 1.05 * rate * t  # an elevon slewing 5 % faster than the nominal limit
    log = {"t": t, "x": np.zeros((n, 12)), "ref": np.zeros((n, 12)), "surfaces": surf,
           "saturated": np.zeros(n, dtype=bool)}
    assert leg_metrics(af, log, 0.0, 1.0, dt)["limit_violations"] == n - 1
    faster = leg_metrics(af, log, 0.0, 1.0, dt, rate_scale=1.1)
    assert faster["limit_violations"] == 0 and faster["time_at_limit_s"] == 0.0
    slower = leg_metrics(af, log, 0.0, 1.0, dt, rate_scale=0.9)
    assert slower["limit_violations"] == n - 1
