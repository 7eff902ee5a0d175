"""The gain schedule as a built artefact: provenance, staleness, onboard load, CLI.

Hashing tests run on copies of the design's inputs in a tmp tree (the real
files are never touched); one real 1-point schedule is built per module.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flightsw import schedule_cli
from flightsw.control import artifact as art
from flightsw.control.schedule import GainSchedule

ROOT = Path(__file__).resolve().parents[3]
SPEC = art.ScheduleSpec(airframe="default", arch="lq-alloc", weights="ours",
                        alts=(5000.0,), machs=(0.45,), dt=0.01, actuators="realistic",
                        config="sitl")


@pytest.fixture
def tree(tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the design's sources, data and config: (code root, config root)."""
    src = tmp_path / "src"
    skip = shutil.ignore_patterns("__pycache__", "datcom", "*.nbi", "*.nbc")
    shutil.copytree(ROOT / "sim", src / "sim", ignore=skip)
    shutil.copytree(ROOT / "src_common", src / "src_common", ignore=skip)
    (src / "flightsw").mkdir()
    shutil.copy(ROOT / "flightsw" / "__init__.py", src / "flightsw" / "__init__.py")
    shutil.copytree(ROOT / "flightsw" / "control", src / "flightsw" / "control", ignore=skip)
    shutil.copytree(ROOT / "config", src / "config")
    return src, src / "config"


def _changed_inputs(a: art.Provenance, b: art.Provenance) -> set[str]:
    return {n for n in a.inputs if a.inputs[n] != b.inputs[n]}


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


# --------------------------------------------------------------------------- provenance


def test_every_input_is_hashed_by_content(tree):
    code, cfg = tree
    p = art.compute_provenance(SPEC, code, cfg)
    # each input's hash is the sha256 of its file, computed here independently
    assert p.inputs["aero_tables"] == hashlib.sha256(
        (code / "sim/data/aero_tables.npz").read_bytes()).hexdigest()
    assert p.inputs["airframe"] == hashlib.sha256(
        (cfg / "airframe/default.yaml").read_bytes()).hexdigest()
    assert p.inputs["weights"] == hashlib.sha256(
        (cfg / "control/lq.yaml").read_bytes()).hexdigest()
    assert p.inputs["allocation"] == hashlib.sha256(
        (cfg / "control/allocation.yaml").read_bytes()).hexdigest()
    for rel in ("sim/aero/buildup.py", "sim/aero/interp.py", "sim/eom.py", "sim/engine.py",
                "src_common/atmosphere.py", "flightsw/control/design.py", "flightsw/control/lq.py"):
        assert p.files[rel] == hashlib.sha256((code / rel).read_bytes()).hexdigest(), rel
    # the key is about content, not where the tree lies: the copy keys as the checkout
    assert p.key == art.compute_provenance(SPEC).key


def test_an_aero_table_change_changes_the_key(tree):
    code, cfg = tree
    before = art.compute_provenance(SPEC, code, cfg)
    path = code / "sim/data/aero_tables.npz"
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    name = next(k for k, v in arrays.items() if v.dtype.kind == "f" and v.size)
    arrays[name] = arrays[name].copy()
    arrays[name].flat[0] += 1e-9
    np.savez(path, **arrays)
    after = art.compute_provenance(SPEC, code, cfg)
    assert _changed_inputs(before, after) == {"aero_tables"}
    assert after.key != before.key
    res = art.check_provenance(before, None, code, cfg)
    assert res.changed == ("sim/data/aero_tables.npz (aero tables)",)


def test_a_buildup_change_changes_the_key_and_is_named(tree):
    code, cfg = tree
    before = art.compute_provenance(SPEC, code, cfg)
    with open(code / "sim/aero/buildup.py", "a") as f:
        f.write("\n# an edit\n")
    (code / "sim/aero/extra.py").write_text("X = 1\n")
    after = art.compute_provenance(SPEC, code, cfg)
    assert _changed_inputs(before, after) == {"code:sim"}
    assert after.key != before.key
    res = art.check_provenance(before, None, code, cfg)
    assert res.changed == ("sim/aero/buildup.py (changed)", "sim/aero/extra.py (new)")
    assert not res.fresh


@pytest.mark.parametrize("rel, old, new, name, label", [
    ("airframe/default.yaml", "mass_kg: 700.0", "mass_kg: 701.0", "airframe", "airframe"),
    ("control/lq.yaml", "max_position_m: [3, 0.5, 0.3]", "max_position_m: [3, 0.5, 0.4]",
     "weights", "LQ weights"),
])
def test_an_airframe_or_weights_change_changes_the_key(tree, rel, old, new, name, label):
    code, cfg = tree
    before = art.compute_provenance(SPEC, code, cfg)
    _edit(cfg / rel, old, new)
    after = art.compute_provenance(SPEC, code, cfg)
    assert _changed_inputs(before, after) == {name}
    assert after.key != before.key
    assert art.check_provenance(before, None, code, cfg).changed == (f"config/{rel} ({label})",)


def test_the_arguments_enter_the_key_and_the_airframe_only_by_content(tree):
    code, cfg = tree
    base = art.compute_provenance(SPEC, code, cfg).key
    by_path = art.ScheduleSpec(str(cfg / "airframe/default.yaml"), "lq-alloc", "ours",
                               (5000,), (0.45,), 0.01)
    assert art.compute_provenance(by_path, code, cfg).key == base
    for other in (art.ScheduleSpec("default", "lq-alloc", "ours", (5000,), (0.45,), 0.02),
                  art.ScheduleSpec("default", "lq-alloc", "ours", (5000,), (0.45,), None),
                  art.ScheduleSpec("default", "lq-alloc", "ours", (5000,), (0.46,), 0.01),
                  art.ScheduleSpec("default", "lq-alloc", "ours-gust", (5000,), (0.45,), 0.01),
                  art.ScheduleSpec("default", "thesis-pinv", "ours", (5000,), (0.45,), 0.01),
                  art.ScheduleSpec("default", "lq-alloc", "ours", (5000,), (0.45,), 0.01,
                                   "instant")):
        p = art.compute_provenance(other, code, cfg)
        assert p.key != base, other
        assert p.inputs["arguments"] != art.compute_provenance(SPEC, code, cfg).inputs[
            "arguments"]


def test_the_hashed_sources_cover_every_file_the_design_reads():
    # a fresh interpreter designs one point with each design model (the gust
    # weights: actuator model, Dryden disturbance, allocation variant; the
    # thesis' force model, which thesis-pinv shares) and lists what it opened
    script = textwrap.dedent("""
        import json, sys
        opened = set()
        sys.addaudithook(lambda ev, a: opened.add(str(a[0])) if ev == "open" else None)
        from flightsw.control.design import build_schedule
        from flightsw.control.weights import load_weights
        from src_common.config import load_airframe
        af = load_airframe("default")
        for arch, w in (("lq-alloc", "ours-gust"), ("thesis-force", "thesis-level")):
            build_schedule(af, arch, load_weights(w), [5000.0], [0.45], 0.01)
        mods = [m.__file__ for m in list(sys.modules.values())
                if getattr(m, "__file__", None)]
        print(json.dumps({"modules": mods, "opened": sorted(opened)}))
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.splitlines()[-1])
    p = art.compute_provenance(SPEC)
    ours = {str((ROOT / rel).resolve()) for rel in p.files}
    repo = (ROOT / "sim", ROOT / "src_common", ROOT / "flightsw", ROOT / "config")
    used = {str(Path(f).resolve()) for f in got["modules"]
            if any(Path(f).resolve().is_relative_to(d) for d in repo)}
    assert used and used <= ours, sorted(used - ours)
    data = {str(Path(f).resolve()) for f in got["opened"]
            if any(Path(f).resolve().is_relative_to(d) for d in repo)
            and not f.endswith((".py", ".pyc")) and "__pycache__" not in f}
    located = {str(art._unlocate(loc, ROOT, ROOT / "config").resolve())
               for loc in p.locations.values()}
    assert data and data <= located, sorted(data - located)


# --------------------------------------------------------------------------- load


def _fake_schedule(alts=(5000.0,), machs=(0.45,)) -> GainSchedule:
    na, nm = len(alts), len(machs)
    return GainSchedule(
        arch="lq-alloc", alts=np.array(alts), machs=np.array(machs),
        K=np.arange(na * nm * 8, dtype=float).reshape(na, nm, 2, 4),
        x_trim=np.zeros((na, nm, 12)),
        u_trim=np.zeros((na, nm, 5)), tau_trim=np.zeros((na, nm, 6)),
        B_act=np.zeros((na, nm, 6, 4)), vt=np.full((na, nm), 150.0), states=("a",) * 4,
        inputs=("b",) * 2, integrators=(), max_cl_real=np.full((na, nm), -0.5),
        meta={"airframe": "src-default"})


def test_lookup_on_a_grid_of_one_altitude_interpolates_in_mach():
    # one altitude, Mach 0.4 and 0.5: at Mach 0.475 three quarters of the way
    s = _fake_schedule(alts=(5000.0,), machs=(0.4, 0.5))
    K, x, u, tau, b = (np.empty(s.K.shape[2:]), np.empty(12), np.empty(5), np.empty(6),
                       np.empty((6, 4)))
    s.lookup(7000.0, 0.475, K, x, u, tau, b)
    np.testing.assert_allclose(K, 0.25 * s.K[0, 0] + 0.75 * s.K[0, 1])
    s.lookup(5000.0, 0.40, K, x, u, tau, b)
    np.testing.assert_array_equal(K, s.K[0, 0])


def test_a_fresh_artefact_loads_with_every_check_made(tree, tmp_path):
    code, cfg = tree
    path = tmp_path / "s.npz"
    art.save_artifact(path, _fake_schedule(), art.compute_provenance(SPEC, code, cfg))
    got = art.load_schedule_artifact(path, SPEC.expect(), code, cfg)
    assert set(got.checked) == {*art.DATA_INPUTS, *art.CODE_GROUPS, "arguments"}
    assert got.unchecked == ()
    assert got.stable
    np.testing.assert_array_equal(got.schedule.K, _fake_schedule().K)


def test_a_stale_artefact_is_refused_in_one_line_with_the_rebuild_command(tree, tmp_path):
    code, cfg = tree
    path = tmp_path / "s.npz"
    art.save_artifact(path, _fake_schedule(), art.compute_provenance(SPEC, code, cfg))
    with open(code / "sim/aero/buildup.py", "a") as f:
        f.write("\n# an edit\n")
    with pytest.raises(art.ScheduleError) as e:
        art.load_schedule_artifact(path, SPEC.expect(), code, cfg)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: stale gain schedule")
    assert "sim/aero/buildup.py (changed)" in msg
    assert msg.endswith(f"rebuild it with: python -m flightsw schedule build --config sitl "
                        f"--out {path}")


def test_an_artefact_for_another_flight_config_is_refused(tree, tmp_path):
    code, cfg = tree
    path = tmp_path / "s.npz"
    art.save_artifact(path, _fake_schedule(), art.compute_provenance(SPEC, code, cfg))
    for key, value, named in (("arch", "thesis-pinv", "arch lq-alloc (config: thesis-pinv)"),
                              ("weights", "ours-gust", "weights ours (config: ours-gust)"),
                              ("dt", 0.005, "dt 0.01 s (config: 0.005 s)"),
                              ("airframe", "thesis", "airframe default (config: thesis)")):
        with pytest.raises(art.ScheduleError, match=r"built for .*" + named.replace(
                "(", r"\(").replace(")", r"\)")):
            art.load_schedule_artifact(path, {**SPEC.expect(), key: value}, code, cfg)


def test_onboard_without_the_simulator_the_unmade_checks_are_named(tree, tmp_path):
    code, cfg = tree
    path = tmp_path / "s.npz"
    art.save_artifact(path, _fake_schedule(), art.compute_provenance(SPEC, code, cfg))
    shutil.rmtree(code / "sim")
    got = art.load_schedule_artifact(path, SPEC.expect(), code, cfg)
    assert set(got.unchecked) == {"aero_tables", "code:sim"}
    assert set(got.checked) == {"airframe", "weights", "allocation", "code:flightsw.control",
                                "code:src_common", "arguments"}
    # and with no config either: only the flight software's own sources are compared
    empty = tmp_path / "noconfig"
    empty.mkdir()
    got = art.load_schedule_artifact(path, SPEC.expect(), code, empty)
    assert set(got.unchecked) == {*art.DATA_INPUTS, "code:sim"}
    assert set(got.checked) == {"code:flightsw.control", "code:src_common", "arguments"}


def test_a_missing_or_foreign_file_names_the_file_and_the_command(tmp_path):
    with pytest.raises(art.ScheduleError, match=r"no such gain-schedule file; build it with: "
                       r"python -m flightsw schedule build --config sitl"):
        art.load_schedule_artifact(tmp_path / "none.npz", SPEC.expect())
    plain = tmp_path / "plain.npz"
    _fake_schedule().save(plain)
    with pytest.raises(art.ScheduleError, match="without provenance"):
        art.load_schedule_artifact(plain)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(art.ScheduleError, match="not a readable gain-schedule file"):
        art.load_schedule_artifact(junk)


# --------------------------------------------------------------------------- built, CLI


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, Path]:
    """A real 1-point schedule built by the CLI: (flight config, artefact)."""
    d = tmp_path_factory.mktemp("built")
    cfg = d / "one.yaml"
    cfg.write_text("airframe: default\narch: lq-alloc\nweights: ours\nactuators: realistic\n"
                   "schedule: {alt_m: [5000], mach: [0.45]}\n")
    out = d / "one.npz"
    assert schedule_cli.main(["build", "--config", str(cfg), "--out", str(out)]) == 0
    return cfg, out


def test_build_writes_a_fresh_stable_artefact(built, capsys):
    cfg, out = built
    sched, prov = art.read_artifact(out)
    assert prov.spec == art.flight_schedule_spec(cfg)
    assert prov.spec.dt == 1.0 / 100.0  # config/executive.yaml base_rate_hz: 100
    assert prov.key == art.compute_provenance(prov.spec).key
    assert prov.built_at and prov.version == "0.1.0"
    assert sched.K.shape[:2] == (1, 1) and np.all(sched.max_cl_real < 0)
    assert schedule_cli.main(["check", str(out), "--config", str(cfg)]) == 0
    assert "fresh" in capsys.readouterr().out


def test_show_prints_provenance_grid_and_stability(built, capsys):
    _, out = built
    assert schedule_cli.main(["show", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["provenance"]["key"] == art.read_artifact(out)[1].key
    assert d["grid"] == {"alt_m": [5000.0], "mach": [0.45]}
    assert d["stable"] is True and len(d["points"]) == 1
    assert schedule_cli.main(["show", str(out)]) == 0
    assert "sim/aero/buildup.py" not in capsys.readouterr().out  # per-file hashes: --json


def test_check_exit_codes(built, tmp_path, capsys):
    cfg, out = built
    # another flight config: the sitl grid is 3 x 3, this file 1 point
    assert schedule_cli.main(["check", str(out), "--config", "sitl"]) == 1
    assert "schedule.alt_m" in capsys.readouterr().out
    # a file designed on another buildup.py than this checkout's
    sched, prov = art.read_artifact(out)
    prov.files["sim/aero/buildup.py"] = "0" * 64
    prov.inputs["code:sim"] = art._group_digest(
        {r: h for r, h in prov.files.items() if art._in_group(r, "code:sim")})
    old = tmp_path / "old.npz"
    art.save_artifact(old, sched, prov)
    assert schedule_cli.main(["check", str(old), "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["changed"] == ["sim/aero/buildup.py (changed)"]
    assert d["rebuild"] == f"python -m flightsw schedule build --config {cfg} --out {old}"
    assert schedule_cli.main(["check", str(tmp_path / "none.npz")]) == 2
    assert "no such gain-schedule file" in capsys.readouterr().err


def test_cli_user_errors_are_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("arch: nosuch\nschedule: {alt_m: [5000], mach: [0.45]}\n")
    assert schedule_cli.main(["build", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"flightsw schedule: {bad}: key 'arch': expected one of "
                   f"('thesis-force', 'thesis-pinv', 'lq-alloc'), got 'nosuch'")
    bad.write_text("schedule: {alt_m: [6000, 5000], mach: [0.45]}\n")
    assert schedule_cli.main(["build", "--config", str(bad)]) == 2
    assert "key 'schedule.alt_m': expected strictly increasing" in capsys.readouterr().err
    assert schedule_cli.main([]) == 2
    assert schedule_cli.main(["build", "--config", "nosuch"]) == 2
    assert "nosuch: no such flight config" in capsys.readouterr().err


def test_the_cache_is_keyed_by_the_artefact_hash(built, tmp_path, monkeypatch):
    from src_common.config import load_airframe

    cfg, out = built
    _, prov = art.read_artifact(out)
    monkeypatch.setenv("SRC_CACHE_DIR", str(tmp_path))
    path = tmp_path / f"schedule-lq-alloc-{prov.key[:16]}.npz"
    # a cache entry under that name but with another recorded key is not reused
    art.save_artifact(path, _fake_schedule(), art.compute_provenance(
        art.ScheduleSpec("default", "lq-alloc", "ours", (5000,), (0.45,), 0.02)))
    sched = art.schedule_for(load_airframe("default"), "lq-alloc", "ours", [5000], [0.45], 0.01)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left
    assert art.read_artifact(path)[1].key == prov.key
    np.testing.assert_allclose(sched.K, art.read_artifact(out)[0].K, rtol=1e-9, atol=1e-9)


def test_onboard_load_and_lookup_with_sim_and_numba_blocked(built):
    cfg, out = built
    script = textwrap.dedent(f"""
        import sys
        import numpy as np

        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("sim", "numba"):
                    raise ImportError("blocked: " + name)
                return None

        sys.meta_path.insert(0, Block())
        try:
            import sim  # noqa: F401
        except ImportError:
            pass
        else:
            raise SystemExit("the blocker did not block")
        from flightsw.control.artifact import flight_schedule_spec, load_schedule_artifact
        got = load_schedule_artifact({str(out)!r}, flight_schedule_spec({str(cfg)!r}).expect())
        s = got.schedule
        K = np.empty(s.K.shape[2:]); x = np.empty(12); u = np.empty(5); tau = np.empty(6)
        b = np.empty((6, 4))
        s.lookup(5100.0, 0.47, K, x, u, tau, b)
        assert np.array_equal(K, s.K[0, 0]) and np.array_equal(u, s.u_trim[0, 0])
        assert got.stable and not got.unchecked, got.unchecked
        bad = [m for m in sys.modules if m.split(".")[0] in ("sim", "numba")]
        assert not bad, bad
        print("ok", len(got.checked))
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["ok", str(len(art.DATA_INPUTS) + len(art.CODE_GROUPS) + 1)]
