"""gcs_tools.replay: the 3D replay of a real (short, in-process) flight log in headless
Chromium, the X3D export, the model's geometry, the index page and ``python -m gcs_tools
replay``.

The browser is Debian's Chromium (/usr/bin/chromium), driven over the DevTools protocol
on a pipe (--remote-debugging-pipe: fds 3 and 4, NUL-separated JSON), with the stdlib
only. The slider is moved by a real mouse click (Input.dispatchMouseEvent).
"""

from __future__ import annotations

import base64
import html.parser
import io
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_tools.cli import EXIT_OK, EXIT_USAGE, main
from gcs_tools.replay import load_frames, src_model, write_index, write_replay

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
FLIGHT_S = 4.0
DEG = np.pi / 180


# ------------------------------------------------------------------ a real flight log
@pytest.fixture(scope="module")
def flight_log(tmp_path_factory):
    """A 4 s in-process flight of the hold scenario in moderate turbulence, logged."""
    from tests.inproc_vehicle import inproc_vehicle

    out = tmp_path_factory.mktemp("flight")
    app, exe, hal, sim = inproc_vehicle(turbulence="moderate", seed=3, log_dir=out / "log")
    assert app.engage().accepted
    exe.run(duration_s=FLIGHT_S)
    app.close()
    return out  # a run's --out folder: the log is in out/log


def _records(run_dir: Path):
    from flightsw.flightlog import read_log

    log = read_log(run_dir)
    r = log.records
    nav_names = list(log.header["elements"]["nav"])
    ref_names = list(log.header["elements"]["x_ref"])
    nav = {k: r["nav"][:, i] for i, k in enumerate(nav_names)}
    ref = {k: r["x_ref"][:, i] for i, k in enumerate(ref_names)}
    return r, nav, ref


# ------------------------------------------------------------------ frames and model
@pytest.mark.slow
def test_frames_are_the_log_at_the_frame_rate(flight_log):
    r, nav, ref = _records(flight_log)
    t = r["t"] - r["t"][0]
    for fps in (25.0, 10.0):
        f = load_frames(flight_log, fps)
        assert f.n == int(np.floor(t[-1] * fps + 1e-9)) + 1 + (t[-1] * fps % 1 > 1e-6)
        # each frame is the record nearest its slot (records at 100 Hz: within 5 ms)
        slots = np.arange(f.n - 1) / fps
        assert np.all(np.abs(f.t[:-1] - slots) <= 0.005 + 1e-9)
        assert f.t[-1] == pytest.approx(t[-1])
        i = f.index
        assert np.array_equal(f.pos, np.column_stack([nav["Xn"], nav["Ye"], nav["Ze"]])[i])
        assert np.allclose(f.euler[:, :2], np.column_stack([nav["phi"], nav["theta"]])[i])
        assert np.array_equal(f.surfaces[:, 1], nav["elevon_left_pos"][i])
        assert np.array_equal(f.surfaces[:, 0], nav["rudder_pos"][i])
        assert np.allclose(f.alt_error, -(nav["Ze"] - ref["Ze"])[i])  # as flightsw/plots.py
        assert np.allclose(f.path_error, np.hypot(nav["Xn"] - ref["Xn"], nav["Ye"] - ref["Ye"])[i])
        assert f.mode_names[f.mode[0]] == "mission"
    # a flight: it moved and the elevons worked in the turbulence
    assert nav["Xn"][-1] - nav["Xn"][0] > 400.0
    assert np.ptp(nav["elevon_left_pos"]) > 2 * DEG


def test_model_is_the_simulators_geometry_and_the_thesis_camera():
    m = src_model()
    af = yaml.safe_load((ROOT / "config/airframe/default.yaml").read_text())
    assert m["disc"]["radius"] == pytest.approx(af["reference"]["span_m"] / 2)  # 3 m disc
    assert m["disc"]["thickness_ratio"] == 0.11  # Appendix F: WingBody scale 1 0.11 1
    fin = np.array(m["fin"]["polygon"] + m["rudder"]["polygon"])
    # Appendix E fin: apex 0.3 m aft of the centre, root chord 1.2 m, 1 m tall (z up = -z body)
    assert fin[:, 0].max() == pytest.approx(-0.3) and fin[:, 0].min() < -1.2 - 0.3 + 1e-9
    assert fin[:, 2].min() == pytest.approx(-1.0) and np.allclose(fin[:, 1], 0)
    assert m["rudder"]["hinge"] == pytest.approx([-0.3 - 0.7 * 1.2, 0, 0])  # 30 % chord rudder
    el = np.array(m["elevon_right"]["polygon"])
    assert el[:, 1].max() == pytest.approx(0.8) and np.allclose(el[:, 2], -0.5)  # tail 0.5 m up
    assert np.allclose(np.array(m["elevon_left"]["polygon"])[:, 1], -el[:, 1])
    flap = np.array(m["flap_right"]["polygon"])
    assert flap[:, 1].min() == pytest.approx(0.3) and flap[:, 1].max() == pytest.approx(0.9)

    def moved(part, angle):  # trailing-edge tip displacement for a positive deflection
        p = m[part]
        k = np.array(p["axis"])
        te = np.array(p["polygon"][-1]) - p["hinge"]  # the root trailing edge
        rotated = te * np.cos(angle) + np.cross(k, te) * np.sin(angle) + k * (k @ te) * (
            1 - np.cos(angle))
        return rotated - te

    assert moved("rudder", 0.1)[1] < -0.01  # trailing edge left
    for part in ("elevon_left", "elevon_right", "flap_left", "flap_right"):
        assert moved(part, 0.1)[2] > 0.01, part  # trailing edge down
    # SRC_Cam: VRML position 1.6 2.2 -11 (x left, y up, z forward; disc radius 3 -> 1.5 m)
    cam = m["camera"]
    assert cam["position"] == pytest.approx([-5.5, -0.8, -1.1])
    x, y, z, w = cam["quaternion"]
    look = -np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    # orientation 0 0.995037 0.0995037 3.14159: a half turn about an axis tilted
    # atan(0.1) from vertical, i.e. forward and pitched down by twice that (11.4 deg)
    pitch = 2 * np.arctan(0.0995037 / 0.995037)
    assert look == pytest.approx([np.cos(pitch), 0, np.sin(pitch)], abs=1e-5)


# ------------------------------------------------------------------ X3D
def _axis_angle_matrix(v):
    k = np.array(v[:3]) / np.linalg.norm(v[:3])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(v[3]) * kx + (1 - np.cos(v[3])) * kx @ kx


def _euler_matrix(phi, theta, psi):  # NED from body, 3-2-1
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    return np.array([[ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
                     [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
                     [-st, sf * ct, cf * ct]])


@pytest.mark.slow
def test_x3d_is_well_formed_and_its_interpolators_match(flight_log, tmp_path):
    write_replay(flight_log, tmp_path / "r.html", tmp_path / "r.x3d", fps=20)
    root = ET.parse(tmp_path / "r.x3d").getroot()
    assert root.tag == "X3D"
    scene = root.find("Scene")
    defs = {e.get("DEF"): e for e in scene.iter() if e.get("DEF")}
    r, nav, _ = _records(flight_log)
    f = load_frames(flight_log, 20)
    clock = defs["Clock"]
    assert clock.tag == "TimeSensor" and clock.get("loop") == "true"
    assert float(clock.get("cycleInterval")) == pytest.approx(r["t"][-1] - r["t"][0], abs=1e-4)
    interps = [e for e in scene if e.tag.endswith("Interpolator")]
    assert {e.get("DEF") for e in interps} == {
        "SRC_Position", "SRC_Attitude", "Rudder_Angle", "ElevonLeft_Angle",
        "ElevonRight_Angle", "FlapLeft_Angle", "FlapRight_Angle"}
    values = {}
    for e in interps:
        key = [float(v) for v in e.get("key").split()]
        kv = [[float(x) for x in row.split()] for row in e.get("keyValue").split(",")]
        width = 3 if e.tag == "PositionInterpolator" else 4
        assert len(key) == len(kv) == f.n and all(len(row) == width for row in kv), e.get("DEF")
        assert key[0] == 0 and key[-1] == pytest.approx(1) and np.all(np.diff(key) > 0)
        values[e.get("DEF")] = np.array(kv)
    # every ROUTE joins existing nodes; the clock drives each interpolator, each drives a node
    routes = [(x.get("fromNode"), x.get("fromField"), x.get("toNode"), x.get("toField"))
              for x in scene.iter("ROUTE")]
    for a, _, b, _ in routes:
        assert a in defs and b in defs
    for e in interps:
        d = e.get("DEF")
        assert ("Clock", "fraction_changed", d, "set_fraction") in routes
        assert any(a == d and fld == "value_changed" for a, fld, _, _ in routes)
    assert ("SRC_Position", "value_changed", "SRC", "set_translation") in routes
    assert ("Rudder_Angle", "value_changed", "Rudder", "set_rotation") in routes
    # the values are the log's: position, attitude (as a rotation matrix), surfaces
    i = f.index
    pos = np.column_stack([nav["Xn"], nav["Ye"], nav["Ze"]])[i]
    assert np.allclose(values["SRC_Position"], pos, atol=2e-3)
    for k in (0, f.n // 2, f.n - 1):
        want = _euler_matrix(nav["phi"][i[k]], nav["theta"][i[k]], nav["psi"][i[k]])
        assert np.allclose(_axis_angle_matrix(values["SRC_Attitude"][k]), want, atol=1e-5)
    assert np.allclose(values["ElevonLeft_Angle"][:, 3], nav["elevon_left_pos"][i], atol=1e-6)
    assert np.allclose(values["Rudder_Angle"][:, 3], nav["rudder_pos"][i], atol=1e-6)
    # the SRC_Cam Viewpoint rides in the SRC transform, as in Appendix F
    src = defs["SRC"]
    assert src.find("Viewpoint").get("DEF") == "SRC_Cam"
    assert "Rudder" in {e.get("DEF") for e in src}


# ------------------------------------------------------------------ CLI
def _run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's errors
        code = exc.code
    err = capsys.readouterr().err
    return code, err


def _empty_log(d: Path) -> Path:
    from flightsw.flightlog import FlightLogWriter
    from flightsw.record import RECORD_DTYPE

    FlightLogWriter(d, RECORD_DTYPE, {}, 1 << 20, 0.5).close()
    return d


@pytest.mark.parametrize("case", ["missing", "not-a-log", "empty", "fps", "out"])
def test_cli_bad_input_is_one_line_naming_it_and_exit_2(case, tmp_path, capsys):
    text = tmp_path / "notes.txt"
    text.write_text("not a flight log\n")
    argv, names = {
        "missing": (["replay", str(tmp_path / "nope")], ["LOG", "nope", "no such file"]),
        "not-a-log": (["replay", str(text)], ["LOG", "notes.txt", "not a flight log"]),
        "empty": (["replay", str(_empty_log(tmp_path / "e"))], ["LOG", "no records"]),
        "fps": (["replay", str(text), "--fps", "0"], ["--fps", "'0'"]),
        "out": (["replay", str(text), "--out", str(text / "x.html")], ["LOG"]),
    }[case]
    code, err = _run(argv, capsys)
    assert code == EXIT_USAGE
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for n in names:
        assert n in err, err


@pytest.mark.slow
def test_cli_writes_the_page_and_x3d_without_a_link(flight_log, tmp_path, capsys, monkeypatch):
    import gcs_tools.link

    def no_link(*a, **k):
        raise AssertionError("replay opened a link")

    monkeypatch.setattr(gcs_tools.link.Link, "__init__", no_link)
    out, x3d = tmp_path / "p" / "replay.html", tmp_path / "p" / "replay.x3d"
    code = main(["replay", str(flight_log), "--out", str(out), "--x3d", str(x3d), "--fps", "10"])
    assert code == EXIT_OK
    assert capsys.readouterr().out.split() == [str(out), str(x3d)]
    page = out.read_text()
    # self-contained: no external script, style, image or font
    assert not any(s in page for s in ('src="http', "src='http", '<link', "@import", "url(http"))
    assert "Copyright © 2010-2024 three.js authors" in page  # the licence travels with it
    data = json.loads(page.split('<script type="application/json" id="replay-data">')[1]
                      .split("</script>")[0])
    assert len(data["t"]) == load_frames(flight_log, 10).n
    ET.parse(x3d)
    # default output: LOG/replay.html for a folder; unwritable --out names --out
    assert main(["replay", str(flight_log)]) == EXIT_OK
    assert (flight_log / "replay.html").is_file()
    (tmp_path / "ro").mkdir()
    code, err = _run(["replay", str(flight_log), "--out", str(tmp_path / "ro" / "f" / "x.html"),
                      "--x3d", str(tmp_path / "p" / "replay.html" / "y.x3d")], capsys)
    assert code == EXIT_USAGE and "--x3d" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------ index page
class _Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.links = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "a":
            self.links.append(a["href"])
        if tag == "img":
            self.links.append(a["src"])


def test_index_links_summary_plots_and_replay_relatively(tmp_path):
    run = tmp_path / "run"
    (run / "plots").mkdir(parents=True)
    summary = run / "summary.json"
    summary.write_text(json.dumps({"final_mode": "mission"}))
    plots = [run / "plots" / "sitl-longitudinal.png", run / "sitl-path.png"]
    for p in plots:
        p.write_bytes(b"\x89PNG\r\n\x1a\n")
    replay = run / "replay.html"
    replay.write_text("<html></html>")
    index = write_index(run, summary, plots, replay)
    assert index == run / "index.html"
    parser = _Links()
    page = index.read_text()
    parser.feed(page)
    hrefs = set(parser.links)
    assert hrefs == {"replay.html", "summary.json", "plots/sitl-longitudinal.png", "sitl-path.png"}
    for h in hrefs:
        assert (run / h).is_file()
    assert "final_mode" in page  # the summary is shown too
    # the folder moved elsewhere keeps working (relative links only)
    moved = tmp_path / "moved"
    shutil.move(run, moved)
    assert all((moved / h).is_file() for h in hrefs)


# ------------------------------------------------------------------ the browser
class Chromium:
    """Headless Chromium over the DevTools protocol on a pipe (fds 3 and 4)."""

    def __init__(self, width: int, height: int):
        if not os.path.exists(CHROMIUM):
            pytest.fail(f"{CHROMIUM} is missing: the replay's browser test needs Debian's "
                        "Chromium (apt-get install chromium)")
        self.profile = tempfile.TemporaryDirectory(prefix="replay-chromium-")
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()
        hi_cmd, hi_out = os.dup(cmd_r), os.dup(out_w)

        def fds():  # the child: the command pipe on fd 3, the answer pipe on fd 4
            os.dup2(hi_cmd, 3)
            os.dup2(hi_out, 4)

        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--hide-scrollbars", "--mute-audio", "--remote-debugging-pipe",
             f"--user-data-dir={self.profile.name}", f"--window-size={width},{height}",
             "about:blank"],
            preexec_fn=fds, close_fds=False, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for fd in (cmd_r, out_w, hi_cmd, hi_out):
            os.close(fd)
        self._buf = b""
        self._id = 0
        self.session = None
        self.events: list[dict] = []
        page = next(t for t in self.call("Target.getTargets")["targetInfos"]
                    if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", targetId=page["targetId"],
                                 flatten=True)["sessionId"]
        self.call("Page.enable")
        self.call("Runtime.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)

    def call(self, method: str, timeout: float = 20.0, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if self.session and not method.startswith("Target."):
            msg["sessionId"] = self.session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                m = json.loads(raw)
                if m.get("id") == self._id:
                    if "error" in m:
                        raise RuntimeError(f"{method}: {m['error']}")
                    return m.get("result", {})
                self.events.append(m)
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"chromium: no answer to {method} in {timeout} s")
            ready, _, _ = select.select([self._out_r], [], [], left)
            if ready:
                chunk = os.read(self._out_r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the DevTools pipe")
                self._buf += chunk

    def eval(self, expr: str):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def click(self, x: float, y: float) -> None:
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left",
                      clickCount=1)

    def screenshot(self) -> np.ndarray:
        from PIL import Image  # matplotlib's dependency (the plot extra)

        png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5.0)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._cmd_w)
        os.close(self._out_r)
        self.profile.cleanup()


def _orange(img: np.ndarray) -> np.ndarray:
    """The disc's orange (#ff7a1a, lit or shaded): hue 15..45 deg, saturated."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    c = r - b
    return (r > 100) & (r >= g) & (g >= b) & (c > 0.5 * r) & (g - b > 0.25 * c) & (
        g - b < 0.75 * c)


def _rect(cr: Chromium, sel: str) -> dict:
    return cr.eval(f"(() => {{ const r = document.querySelector('{sel}')"
                   ".getBoundingClientRect(); return {x: r.left, y: r.top, w: r.width, "
                   "h: r.height}; })()")


def _wait(cr: Chromium, expr: str, what: str, timeout: float = 15.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cr.eval(expr)
        if v:
            return v
        time.sleep(0.05)
    status = cr.eval("document.getElementById('status').textContent")
    raise AssertionError(f"{what} within {timeout} s (page status: {status!r})")


@pytest.mark.slow
def test_replay_in_headless_chromium_shows_the_aircraft_and_the_slider_moves_it(flight_log,
                                                                                tmp_path):
    page = write_replay(flight_log, tmp_path / "replay.html", fps=25)
    r, nav, _ = _records(flight_log)
    t_rec = r["t"] - r["t"][0]
    cr = Chromium(1000, 640)
    try:
        cr.call("Page.navigate", url=page.resolve().as_uri())
        _wait(cr, "window.replay && (window.replay.ready || window.replay.error) && "
              "JSON.stringify(window.replay.error)", "the page is ready")
        assert cr.eval("window.replay.error") is None
        assert cr.eval("window.replay.frames") == load_frames(flight_log, 25).n
        pose0 = cr.eval("window.replay.pose()")
        assert pose0["t"] == 0 and pose0["view"] == "chase"
        assert pose0["position_ned"] == pytest.approx([nav["Xn"][0], nav["Ye"][0],
                                                       nav["Ze"][0]], abs=1e-2)

        view = _rect(cr, "#view3d")
        x0, y0, w, h = (int(round(view[k])) for k in ("x", "y", "w", "h"))
        shot1 = cr.screenshot()[y0:y0 + h, x0:x0 + w]
        # not blank: many colours, real contrast
        assert shot1.std() > 20 and len(np.unique(shot1.reshape(-1, 3), axis=0)) > 200
        # the aircraft: the disc's orange, a good part of the chase view, in its middle
        mask = _orange(shot1)
        assert mask.mean() > 0.02, f"orange pixels: {mask.mean():.4f}"
        ys, xs = np.nonzero(mask)
        assert 0.25 * w < xs.mean() < 0.75 * w and 0.25 * h < ys.mean() < 0.75 * h
        assert _orange(shot1[:, : w // 8]).mean() < 1e-3  # not everywhere

        # a real click on the slider at 70 % of its width: an input event moves the replay
        s = _rect(cr, "#time")
        cr.click(s["x"] + 0.7 * s["w"], s["y"] + s["h"] / 2)
        pose = _wait(cr, "window.replay.pose().t > 0 && window.replay.pose()", "the slider "
                     "moved the time")
        t = pose["t"]
        assert 0.6 * t_rec[-1] < t < 0.8 * t_rec[-1]
        assert float(cr.eval("document.getElementById('time').value")) == pytest.approx(t)
        # the scene's pose is the log's at that time
        want = [np.interp(t, t_rec, nav[k]) for k in ("Xn", "Ye", "Ze")]
        assert pose["position_ned"] == pytest.approx(want, abs=0.05)
        assert np.hypot(*np.subtract(pose["position_ned"][:2], pose0["position_ned"][:2])) > 200
        for j, k in enumerate(("phi", "theta", "psi")):
            want = np.interp(t, t_rec, np.unwrap(nav[k]))
            diff = (pose["euler_rad"][j] - want + np.pi) % (2 * np.pi) - np.pi
            assert abs(diff) < 0.01, k
        for k in ("rudder", "elevon_left", "elevon_right", "flap"):
            got = pose["surfaces_rad"][k if k != "flap" else "flap_left"]
            assert got == pytest.approx(np.interp(t, t_rec, nav[f"{k}_pos"]), abs=0.02), k
        assert pose["surfaces_rad"]["flap_right"] == pose["surfaces_rad"]["flap_left"]
        assert max(abs(pose["surfaces_rad"][k] - pose0["surfaces_rad"][k])
                   for k in ("elevon_left", "elevon_right")) > 0.2 * DEG

        shot2 = cr.screenshot()[y0:y0 + h, x0:x0 + w]
        assert np.abs(shot2 - shot1).mean() > 0.5  # the picture changed with the pose
        assert _orange(shot2).mean() > 0.02

        # the orbit view keeps the aircraft in the middle of the picture
        b = _rect(cr, "#view")
        cr.click(b["x"] + b["w"] / 2, b["y"] + b["h"] / 2)
        _wait(cr, "window.replay.view() === 'orbit'", "the view button switched to orbit")
        shot3 = cr.screenshot()[y0:y0 + h, x0:x0 + w]
        mask = _orange(shot3)
        assert mask.mean() > 0.005
        ys, xs = np.nonzero(mask)
        assert 0.3 * w < xs.mean() < 0.7 * w and 0.3 * h < ys.mean() < 0.7 * h
        # play at 5x from 70 %: the clock runs and stops at the end of the flight
        cr.eval("(() => { const s = document.getElementById('speed'); s.value = '5'; "
                "s.dispatchEvent(new Event('change')); })()")
        p = _rect(cr, "#play")
        cr.click(p["x"] + p["w"] / 2, p["y"] + p["h"] / 2)
        end = _wait(cr, "(() => { const p = window.replay.pose(); return !p.playing && "
                    "p.t === window.replay.duration && p; })()", "playing to the end")
        assert end["speed"] == 5 and end["t"] == pytest.approx(t_rec[-1], abs=1e-3)
        assert end["position_ned"] == pytest.approx([nav[k][-1] for k in ("Xn", "Ye", "Ze")],
                                                    abs=0.01)
        errors = [e for e in cr.events if e.get("method") == "Runtime.exceptionThrown"]
        assert not errors, errors
    finally:
        cr.close()


def test_a_departed_flights_x3d_grid_stays_bounded(flight_log):
    # a flight that departed runs its position to 1e30 m (or NaN): the replay is still
    # written, its ground grid widened, not sized by the runaway (it was an allocation
    # error that stopped `flightsw sitl` at its replay step)
    import dataclasses

    from gcs_tools.replay.x3d import MAX_GRID_LINES, _grid

    f = load_frames(flight_log, 20)
    pos = f.pos.copy()
    pos[-3:, 0] = [1e12, 1e30, np.nan]
    g = _grid(dataclasses.replace(f, pos=pos))
    lines = g.split('coordIndex="')[1].split('"')[0].split().count("-1")
    assert 4 <= lines <= 2 * MAX_GRID_LINES
    assert "nan" not in g.lower() and "inf" not in g.lower()
