"""The flight log: format round trip, flushing on the caller's clock, rotation,
damage detection, the drain task, the config, the CLI and a real SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from flightsw.flightlog import (
    FlightLogError,
    FlightLogTask,
    FlightLogWriter,
    flight_arrays,
    load_flightlog_config,
    read_log,
)
from flightsw.flightlog.cli import main as log_main
from flightsw.flightlog.config import parse_flightlog_config
from flightsw.flightlog.format import CHUNK_HEAD, FILE_HEAD, MAGIC
from flightsw.record import RECORD_DTYPE, RecordRing, new_record
from src_common import state as S
from src_common.config import ConfigError

MODES = ["standby", "mission", "hold", "terminate"]
ISZ = RECORD_DTYPE.itemsize
REPO = Path(__file__).resolve().parents[2]


def random_records(n: int, seed: int = 0) -> np.ndarray:
    """Every byte of every field random (floats include NaN/inf patterns), pad zero."""
    rng = np.random.default_rng(seed)
    r = np.frombuffer(rng.bytes(n * ISZ), dtype=RECORD_DTYPE).copy()
    r["_pad"] = 0
    r["tick"] = np.arange(n)
    return r


def ticks(n: int, dt: float = 0.01, t0: float = 0.0) -> np.ndarray:
    r = np.zeros(n, RECORD_DTYPE)
    r["tick"] = np.arange(n)
    r["t"] = t0 + dt * np.arange(n)
    return r


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(offset, count) of every chunk, parsed by hand from the documented layout."""
    data = path.read_bytes()
    hlen = struct.unpack_from("<I", data, 12)[0]
    pos, out = 20 + hlen, []
    while pos < len(data):
        assert data[pos:pos + 4] == b"SRCK"
        count = struct.unpack_from("<I", data, pos + 8)[0]
        out.append((pos, count))
        pos += 16 + count * ISZ
    return out


# --------------------------------------------------------------------------- format


def test_round_trip_of_every_field_and_the_header(tmp_path):
    recs = random_records(700, seed=1)
    meta = {"airframe": "default", "mission": "hold-5000", "config": {"sha": "abc"}}
    with FlightLogWriter(tmp_path, RECORD_DTYPE, meta, 1 << 30, 0.5, mode_names=MODES,
                         chunk_records=64) as w:
        w.write(recs[0], 0.0)  # a 0-d record
        w.write(recs[1:2], 0.0)
        w.write(recs[2:9], 0.1)
        w.write(recs[9:9], 0.2)  # nothing
        w.write(recs[9:600], 0.3)  # more than a chunk at once
        w.write(recs[600:], 0.4)
    log = read_log(w.files[0])
    assert log.records.tobytes() == recs.tobytes()  # bit for bit, NaN payloads too
    assert not log.truncated and log.files == [str(w.files[0])]
    assert log.meta == meta and log.mode_names == MODES and log.mode_name(2) == "hold"
    assert log.mode_name(9) == "mode9"
    h = log.header
    assert h["version"] == [1, 0] and h["itemsize"] == 536 and h["byteorder"] == "little"
    assert h["elements"]["u_cmd"] == list(S.ACT_NAMES)
    assert h["units"]["nav"][S.NAV_ALT] == "m" and h["units"]["t"] == "s"


def test_file_layout_is_the_documented_one(tmp_path):
    recs = ticks(5)
    with FlightLogWriter(tmp_path, RECORD_DTYPE, {}, 1 << 30, 0.5) as w:
        w.write(recs, 0.0)
    data = w.files[0].read_bytes()
    assert data[:8] == b"\x89SRCLOG\n" == MAGIC
    major, minor, hlen, hcrc = struct.unpack_from("<HHII", data, 8)
    assert (major, minor) == (1, 0) and (20 + hlen) % 8 == 0
    assert zlib.crc32(data[20:20 + hlen]) == hcrc
    assert json.loads(data[20:20 + hlen])["format"] == "srclog"
    c = 20 + hlen
    magic, crc, count, reserved = struct.unpack_from("<4sIII", data, c)
    assert (magic, count, reserved) == (b"SRCK", 5, 0)
    assert zlib.crc32(data[c + 8:]) == crc and len(data) == c + 16 + 5 * 536
    assert np.frombuffer(data, RECORD_DTYPE, 5, c + 16).tobytes() == recs.tobytes()
    assert FILE_HEAD.size == 20 and CHUNK_HEAD.size == 16


def test_fsync_mode_writes_the_same_log(tmp_path):
    recs = random_records(30, seed=5)
    with FlightLogWriter(tmp_path, RECORD_DTYPE, {}, 10 * ISZ, 0.1, fsync=True) as w:
        for k in range(0, 30, 5):
            w.write(recs[k:k + 5], 0.05 * k)
    assert len(w.files) > 1 and read_log(tmp_path).records.tobytes() == recs.tobytes()


def test_meta_that_is_not_json_fails_at_start(tmp_path):
    with pytest.raises(ValueError):
        FlightLogWriter(tmp_path, RECORD_DTYPE, {"x": float("nan")}, 1 << 20, 0.5)
    with pytest.raises(TypeError):
        FlightLogWriter(tmp_path / "b", RECORD_DTYPE, {"x": object()}, 1 << 20, 0.5)


# --------------------------------------------------------------------------- flushing


def test_data_reaches_the_os_on_the_callers_clock(tmp_path):
    # t_now far from any wall clock: only the argument decides
    w = FlightLogWriter(tmp_path, RECORD_DTYPE, {}, 1 << 30, 0.5, chunk_records=1000)
    path = w.files[0]
    head = path.stat().st_size
    recs = ticks(100)
    t0 = 1.0e6
    for k in range(5):  # 0.0 .. 0.4 s after the first record: buffered
        w.write(recs[10 * k:10 * k + 10], t0 + 0.1 * k)
        assert path.stat().st_size == head and w.pending == 10 * (k + 1)
    w.write(recs[50:60], t0 + 0.5)  # the oldest has waited 0.5 s
    assert path.stat().st_size == head + 16 + 60 * ISZ and w.pending == 0
    w.write(recs[60:70], t0 + 0.6)
    w.poll(t0 + 1.0)  # records 60..69 arrived at 0.6: 0.4 s old, kept
    assert path.stat().st_size == head + 16 + 60 * ISZ and w.pending == 10
    w.poll(t0 + 1.2)  # no new records, but the oldest has waited long enough
    assert path.stat().st_size == head + 2 * 16 + 70 * ISZ
    w.write(recs[70:], t0 + 1.1)
    w.close()
    assert len(read_log(path).records) == 100
    with pytest.raises(ValueError):
        w.write(recs[:1], t0 + 2.0)


def test_a_full_buffer_is_written_at_once(tmp_path):
    w = FlightLogWriter(tmp_path, RECORD_DTYPE, {}, 1 << 30, 1.0, chunk_records=4)
    w.write(ticks(10), 0.0)
    assert w.chunks_written == 2 and w.pending == 2 and w.records_written == 8
    w.close()
    assert [c for _, c in chunk_offsets(w.files[0])] == [4, 4, 2]


# --------------------------------------------------------------------------- rotation


def test_rotation_writes_several_files_read_back_as_one(tmp_path):
    recs = random_records(1000, seed=2)
    rotate = 20 * ISZ
    with FlightLogWriter(tmp_path, RECORD_DTYPE, {"m": 1}, rotate, 0.05,
                         chunk_records=7) as w:
        for k in range(0, 1000, 10):
            w.write(recs[k:k + 10], 0.01 * k)
    names = [p.name for p in w.files]
    assert len(names) >= 10
    assert names == [f"flight-{i:04d}.srclog" for i in range(1, len(names) + 1)]
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # no empty extra file
    log = read_log(tmp_path)
    assert log.records.tobytes() == recs.tobytes() and log.files == [str(p) for p in w.files]
    first = 0
    for i, p in enumerate(w.files):
        part = read_log(p)
        assert part.header["file_index"] == i + 1 and part.header["first_record"] == first
        assert part.flight_id == w.flight_id and part.meta == {"m": 1}
        assert part.records.tobytes() == recs[first:first + len(part.records)].tobytes()
        # a file is closed by the first chunk that takes it to the rotation size
        last_chunk = 16 + chunk_offsets(p)[-1][1] * ISZ
        assert p.stat().st_size - last_chunk < rotate
        first += len(part.records)


def test_folder_lookup_and_several_flights_in_one_folder(tmp_path):
    log_dir = tmp_path / "log"
    with FlightLogWriter(log_dir, RECORD_DTYPE, {"run": 1}, 10 * ISZ, 0.1) as a:
        a.write(ticks(30), 0.0)
    assert read_log(tmp_path).flight_id == a.flight_id  # DIR/log/ when DIR has none
    with FlightLogWriter(log_dir, RECORD_DTYPE, {"run": 2}, 10 * ISZ, 0.1) as b:
        b.write(ticks(12), 0.0)
    assert b.files[0].name == f"flight-{len(a.files) + 1:04d}.srclog"  # numbers on
    last = read_log(log_dir)
    assert last.meta == {"run": 2} and len(last.records) == 12
    assert last.other_flights == [a.flight_id]
    first = read_log(log_dir, flight=a.flight_id[:8])
    assert first.meta == {"run": 1} and len(first.records) == 30
    with pytest.raises(FlightLogError, match="matches 0"):
        read_log(log_dir, flight="zz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FlightLogError, match="no .*srclog"):
        read_log(tmp_path / "empty")


# --------------------------------------------------------------------------- damage


def _three_chunk_log(tmp_path: Path) -> tuple[Path, np.ndarray, list[tuple[int, int]]]:
    recs = random_records(13, seed=3)
    w = FlightLogWriter(tmp_path / "src", RECORD_DTYPE, {}, 1 << 30, 1.0, chunk_records=5)
    w.write(recs, 0.0)
    w.close()
    chunks = chunk_offsets(w.files[0])
    assert [c for _, c in chunks] == [5, 5, 3]
    return w.files[0], recs, chunks


def test_a_truncated_last_chunk_is_skipped_and_flagged_at_every_cut(tmp_path):
    path, recs, chunks = _three_chunk_log(tmp_path)
    data = path.read_bytes()
    start = chunks[2][0]
    cut_file = tmp_path / "cut.srclog"
    cut_file.write_bytes(data)
    for cut in range(len(data) - 1, start, -1):  # shrinking in place is fast
        os.truncate(cut_file, cut)
        log = read_log(cut_file)
        assert log.truncated, cut
        assert log.records.tobytes() == recs[:10].tobytes(), cut
    cut_file.write_bytes(data[:start])  # exactly between chunks: complete
    log = read_log(cut_file)
    assert not log.truncated and len(log.records) == 10
    cut_file.write_bytes(data + bytes(4096))  # a zero-filled tail (power loss)
    log = read_log(cut_file)
    assert log.truncated and log.records.tobytes() == recs.tobytes()


def test_a_file_cut_inside_its_header_is_a_truncated_last_file(tmp_path):
    d = tmp_path / "log"
    with FlightLogWriter(d, RECORD_DTYPE, {}, 4 * ISZ, 0.1, chunk_records=4) as w:
        w.write(ticks(12), 0.0)
    assert len(w.files) == 3
    last = w.files[-1]
    data = last.read_bytes()
    for cut in (0, 5, 19, 40):
        last.write_bytes(data[:cut])
        log = read_log(d)
        assert log.truncated and len(log.records) == 8 and len(log.files) == 3
    # the same damage in a file that is not the last is an error
    w.files[0].write_bytes(w.files[0].read_bytes()[:30])
    with pytest.raises(FlightLogError, match="flight-0001.srclog.*later files follow"):
        read_log(d)


def test_crc_damage_in_the_middle_is_an_error_naming_file_and_offset(tmp_path):
    path, recs, chunks = _three_chunk_log(tmp_path)
    data = bytearray(path.read_bytes())
    mid = chunks[1][0]
    data[mid + 16 + 100] ^= 0x01  # one bit of the second chunk's payload
    bad = tmp_path / "bad.srclog"
    bad.write_bytes(bytes(data))
    with pytest.raises(FlightLogError) as exc:
        read_log(bad)
    assert exc.value.offset == mid and str(bad) in str(exc.value)
    assert f"offset {mid}" in str(exc.value)
    salvaged = read_log(bad, salvage=True)
    assert salvaged.skipped_chunks == 1 and salvaged.skipped_bytes == 16 + 5 * ISZ
    assert salvaged.records.tobytes() == np.concatenate([recs[:5], recs[10:]]).tobytes()
    assert not salvaged.truncated
    # a damaged count (CRC covers it) is caught the same way
    data = bytearray(path.read_bytes())
    data[mid + 8] ^= 0x02
    bad.write_bytes(bytes(data))
    with pytest.raises(FlightLogError):
        read_log(bad)
    # damage in the last chunk of the last file: a crashed write, skipped
    data = bytearray(path.read_bytes())
    data[chunks[2][0] + 20] ^= 0x80
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert log.truncated and log.records.tobytes() == recs[:10].tobytes()
    # header damage
    data = bytearray(path.read_bytes())
    data[30] ^= 0x01
    bad.write_bytes(bytes(data))
    with pytest.raises(FlightLogError, match="header CRC"):
        read_log(bad)


def test_foreign_files_and_other_versions_are_refused(tmp_path):
    f = tmp_path / "x.srclog"
    f.write_bytes(b"hello, world, this is not a log\n")
    with pytest.raises(FlightLogError, match="bad magic"):
        read_log(f)
    path, _, _ = _three_chunk_log(tmp_path)
    data = bytearray(path.read_bytes())
    data[8:10] = struct.pack("<H", 2)
    f.write_bytes(bytes(data))
    with pytest.raises(FlightLogError, match="format version 2.0"):
        read_log(f)


# --------------------------------------------------------------------------- drain task


def test_task_drains_the_ring_and_counts_lost_records(tmp_path):
    ring = RecordRing(64)
    w = FlightLogWriter(tmp_path, RECORD_DTYPE, {}, 1 << 30, 0.5, mode_names=MODES)
    task = FlightLogTask(ring, w, batch=16)
    rec = new_record()
    k = 0

    def publish(n):
        nonlocal k
        for _ in range(n):
            rec["tick"] = k
            rec["t"] = 0.01 * k
            ring.publish(rec)
            k += 1

    for _ in range(50):  # 100 Hz chain, 10 Hz drain
        publish(10)
        task.run(0.01 * k)
    assert task.records == 500 and task.lost == 0
    publish(100)  # the drain misses 10 periods; the ring holds 64
    task.run(0.01 * k)
    assert task.lost == 36 and task.records == 564
    publish(7)
    task.close(0.01 * k)
    assert w.closed
    log = read_log(tmp_path)
    t = log.records["tick"]
    assert len(t) == 571 and t[0] == 0 and t[-1] == 606
    assert np.count_nonzero(np.diff(t) != 1) == 1 and t[500] == 536  # the one gap


# --------------------------------------------------------------------------- config


def test_shipped_config_and_its_sigkill_bound():
    cfg = load_flightlog_config(control_rate_hz=100.0)
    assert cfg.max_loss_s <= 1.0
    assert cfg.flush_interval_s + 1.0 / cfg.drain_rate_hz == cfg.max_loss_s
    assert cfg.rotate_bytes > 0 and cfg.ring_capacity >= 2 * 100.0 / cfg.drain_rate_hz


GOOD = {"subdir": "log", "rotate_mb": 1.0, "flush_interval_s": 0.5, "fsync": False,
        "ring_capacity": 64, "drain_rate_hz": 10.0, "chunk_records": 32}


@pytest.mark.parametrize("change, key", [
    ({"flush_interval_s": 1.5}, "flush_interval_s"),
    ({"flush_interval_s": 0.95}, "flush_interval_s"),  # + 0.1 s of drain period > 1 s
    ({"drain_rate_hz": 0.5, "flush_interval_s": 0.1}, "flush_interval_s"),
    ({"ring_capacity": 1}, "ring_capacity"),
    ({"ring_capacity": 19}, "ring_capacity"),  # < 2 drain periods at 100 Hz
    ({"rotate_mb": 0}, "rotate_mb"),
    ({"fsync": "yes"}, "fsync"),
    ({"subdir": "../x"}, "subdir"),
    ({"colour": 1}, "colour"),
])
def test_config_errors_name_file_and_key(change, key):
    data = dict(GOOD, **change)
    parse_flightlog_config(GOOD, "f.yaml", control_rate_hz=100.0)
    with pytest.raises(ConfigError) as exc:
        parse_flightlog_config(data, "f.yaml", control_rate_hz=100.0)
    assert exc.value.path == "f.yaml" and exc.value.key == key
    missing = dict(GOOD)
    del missing["drain_rate_hz"]
    with pytest.raises(ConfigError, match="drain_rate_hz"):
        parse_flightlog_config(missing, "f.yaml")


# --------------------------------------------------------------------------- CLI, CSV, arrays


def _flight(tmp_path: Path) -> tuple[Path, np.ndarray]:
    r = ticks(300, dt=0.01, t0=5.0)
    r["mode"][:100] = 0
    r["mode"][100:250] = 1
    r["mode"][250:] = 2
    r["t_mission"] = r["t"] - 5.0
    r["nav_age_s"] = 0.01
    r["nav_age_s"][200] = 0.35
    r = np.delete(r, np.s_[150:153])  # three ticks missing
    d = tmp_path / "run" / "log"
    with FlightLogWriter(d, RECORD_DTYPE, {"mission": "m"}, 1 << 30, 0.5,
                         mode_names=MODES) as w:
        w.write(r, 0.0)
    return tmp_path / "run", r


def test_cli_json_summary(tmp_path, capsys):
    run, r = _flight(tmp_path)
    assert log_main([str(run), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["records"] == 297 and s["truncated"] is False
    assert s["duration_s"] == pytest.approx(2.99)
    assert s["t_first"] == pytest.approx(5.0) and s["t_last"] == pytest.approx(7.99)
    assert s["modes"] == [[5.0, "standby"], [pytest.approx(6.0), "mission"],
                          [pytest.approx(7.5), "hold"]]
    assert s["final_mode"] == "hold"
    assert s["missing_ticks"] == 3 and s["tick_gaps"] == [[149, 3]]
    assert s["max_nav_age_s"] == pytest.approx(0.35)
    assert s["meta"] == {"mission": "m"} and len(s["files"]) == 1


def test_cli_csv_has_named_columns(tmp_path, capsys):
    run, r = _flight(tmp_path)
    r["nav"][:, S.NAV_ALPHA] = np.linspace(0, 0.1, len(r))
    r["u_out"][:, S.THROTTLE] = 0.75
    d = tmp_path / "b"
    with FlightLogWriter(d, RECORD_DTYPE, {}, 1 << 30, 0.5, mode_names=MODES) as w:
        w.write(r, 0.0)
    out = tmp_path / "out.csv"
    assert log_main([str(d), "--csv", str(out)]) == 0
    assert "wrote 297 rows" in capsys.readouterr().out
    header = out.read_text().splitlines()[0].split(",")
    assert header[:4] == ["tick", "t", "t_mission", "nav.t"]
    assert "nav.alpha" in header and "x_ref.Ze" in header and "unmet.M" in header
    assert "u_out.throttle" in header and "u_cmd.elevon_left" in header
    assert "_pad" not in ",".join(header)
    assert len(header) == 18 + 26 + 12 + 5 + 5 + 5 + 6  # 18 scalars, 6 arrays
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (297, len(header))
    np.testing.assert_allclose(table[:, header.index("nav.alpha")], r["nav"][:, S.NAV_ALPHA],
                               rtol=1e-14)
    assert np.all(table[:, header.index("u_out.throttle")] == 0.75)
    assert np.array_equal(table[:, header.index("mode")], r["mode"])


def test_cli_bad_path_is_one_line_and_exit_2(tmp_path, capsys):
    assert log_main([str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope" in err and "Traceback" not in err
    run, _ = _flight(tmp_path)
    assert log_main([str(run), "--csv", str(tmp_path / "no" / "dir" / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x.csv" in err


def test_flight_arrays_are_the_telemetry_arrays():
    r = random_records(20, seed=4)
    a = flight_arrays(r)
    assert set(a) == {"t", "x", "ref", "surfaces", "thrust", "u"}
    nav = r["nav"]
    assert np.array_equal(a["t"], r["t_mission"], equal_nan=True)
    assert np.array_equal(a["x"], nav[:, 1:13], equal_nan=True)
    assert np.array_equal(a["surfaces"], nav[:, 20:24], equal_nan=True)
    assert np.array_equal(a["thrust"], nav[:, 19], equal_nan=True)
    assert np.array_equal(a["ref"], r["x_ref"], equal_nan=True)
    assert np.array_equal(a["u"], r["u_cmd"], equal_nan=True)
    assert a["x"].shape == (20, 12) and a["x"].flags.c_contiguous


# --------------------------------------------------------------------------- SIGKILL

CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from flightsw.flightlog import FlightLogTask, FlightLogWriter, load_flightlog_config
    from flightsw.record import RECORD_DTYPE, RecordRing, new_record

    cfg = load_flightlog_config(control_rate_hz=100.0)
    ring = RecordRing(cfg.ring_capacity)
    w = FlightLogWriter(sys.argv[1], RECORD_DTYPE, {"test": "sigkill"}, cfg.rotate_bytes,
                        cfg.flush_interval_s, fsync=cfg.fsync, chunk_records=cfg.chunk_records)
    task = FlightLogTask(ring, w)
    every = round(100.0 / cfg.drain_rate_hz)
    rec = new_record()
    t0 = time.monotonic()
    print("go", flush=True)
    k = 0
    while True:
        t = time.monotonic()  # this process's clock, handed to the log as t_now
        rec["tick"] = k
        rec["t"] = t
        ring.publish(rec)
        if k % every == 0:
            task.run(t)
        k += 1
        time.sleep(max(0.0, t0 + 0.01 * k - time.monotonic()))
""")


def test_sigkill_loses_at_most_one_second(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], stdout=subprocess.PIPE,
                            env=env, cwd=str(REPO))
    try:
        assert proc.stdout.readline().strip() == b"go"
        time.sleep(2.5)
        t_kill = time.monotonic()  # CLOCK_MONOTONIC is the same clock in both processes
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    log = read_log(tmp_path)
    t = log.records["t"]
    assert len(t) > 150  # ~2.5 s at 100 Hz, less the unflushed tail
    assert t_kill - t[-1] <= 1.0
    assert np.all(np.diff(log.records["tick"]) == 1) and log.records["tick"][0] == 0

