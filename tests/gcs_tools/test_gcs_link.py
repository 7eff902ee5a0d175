"""gcs_tools.link and the CLI's errors: addresses, signing keys, per-datagram parsing,
udpin/udpout against a fake vehicle, no vehicle, bad arguments."""

from __future__ import annotations

import socket
import time

import pytest
from gcs_fake_vehicle import FakeVehicle
from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools.cli import EXIT_UNAVAILABLE, EXIT_USAGE, main
from gcs_tools.link import Link, LinkError, UsageError, load_signing_key, parse_address


def test_parse_address():
    assert str(parse_address("udpin:0.0.0.0:14540")) == "udpin:0.0.0.0:14540"
    assert parse_address("udp:127.0.0.1:14550").mode == "udpin"
    a = parse_address("udpout:127.0.0.1:14580")
    assert (a.mode, a.host, a.port) == ("udpout", "127.0.0.1", 14580)
    for bad in ("tcp:1.2.3.4:5", "udpin:14540", "udpout:host:x", "udpin:h:70000", "udpout:h:0"):
        with pytest.raises(UsageError, match="--connect"):
            parse_address(bad)


def test_signing_key_file(tmp_path):
    good = tmp_path / "key"
    good.write_text("00112233445566778899aabbccddeeff" * 2 + "\n")
    assert load_signing_key(str(good)) == bytes.fromhex("00112233445566778899aabbccddeeff" * 2)
    short = tmp_path / "short"
    short.write_text("abcd")
    with pytest.raises(UsageError, match=r"--signing-key: .*short: expected 64 hex.* found 4"):
        load_signing_key(str(short))
    nothex = tmp_path / "nothex"
    nothex.write_text("zz" * 32)
    with pytest.raises(UsageError, match="not hexadecimal"):
        load_signing_key(str(nothex))
    with pytest.raises(UsageError, match="no such file"):
        load_signing_key(str(tmp_path / "missing"))


def _frame(mav: mavlink2.MAVLink, msg) -> bytes:
    return bytes(msg.pack(mav))


def test_each_datagram_parsed_on_its_own():
    """A frame cut short at the end of one datagram must not swallow the next datagram's
    frames (pymavlink's stream parser would: it waits for the missing bytes)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = _frame(mav, mav.heartbeat_encode(1, 12, 0, 0, 4))
    att = _frame(mav, mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0))
    link = Link(parse_address("udpin:127.0.0.1:0"))
    try:
        first = link.parse_datagram(hb + att[:10])
        second = link.parse_datagram(att + hb)
    finally:
        link.close()
    assert [m.get_type() for m in first] == ["HEARTBEAT"]
    assert [m.get_type() for m in second] == ["ATTITUDE", "HEARTBEAT"]
    # the stream parser, fed the same two datagrams, loses the ATTITUDE of the second
    stream = mavlink2.MAVLink(None)
    stream.robust_parsing = True
    got = [m.get_type() for d in (hb + att[:10], att + hb) for m in (stream.parse_buffer(d) or [])
           if m.get_type() != "BAD_DATA"]
    assert got.count("ATTITUDE") < 1


def test_udpout_and_udpin_find_the_vehicle():
    with FakeVehicle() as v:
        with Link(parse_address(f"udpout:127.0.0.1:{v.port}")) as link:
            hb = link.connect(3.0)
            assert (link.target_system, link.target_component) == (1, 1)
            assert hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4
    # udpin: we listen, the vehicle sends to our (ephemeral) port, we answer its address
    link = Link(parse_address("udpin:127.0.0.1:0"))
    with link, FakeVehicle(endpoints=[("127.0.0.1", link.local_port)]) as v:
        link.connect(3.0)
        assert link.peer == ("127.0.0.1", v.port)
        deadline = time.monotonic() + 3.0
        while not v.of_type("HEARTBEAT") and time.monotonic() < deadline:
            link.receive(0.1)
        gcs = v.of_type("HEARTBEAT")[0]
        assert (gcs.get_srcSystem(), gcs.type) == (255, mavlink2.MAV_TYPE_GCS)


def test_target_selects_the_system():
    with FakeVehicle(sysid=7) as v:
        with Link(parse_address(f"udpout:127.0.0.1:{v.port}")) as link:
            with pytest.raises(LinkError, match="no heartbeat from vehicle 3 on udpout"):
                link.connect(0.5, target=3)
        with Link(parse_address(f"udpout:127.0.0.1:{v.port}")) as link:
            link.connect(2.0, target=7)
            assert link.target_system == 7


def _silent_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_no_vehicle_exits_3_with_one_line_within_the_timeout(capsys):
    port = _silent_port()
    t0 = time.monotonic()
    rc = main(["--connect", f"udpout:127.0.0.1:{port}", "--timeout", "1", "arm"])
    took = time.monotonic() - t0
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == EXIT_UNAVAILABLE == 3
    assert err[-1] == (f"python -m gcs_tools: no heartbeat from a vehicle on "
                       f"udpout:127.0.0.1:{port} within 1 s")
    assert "Traceback" not in "\n".join(err)
    assert 0.9 < took < 2.0


def test_command_without_ack_times_out(capsys):
    with FakeVehicle(drop_commands=100) as v:
        t0 = time.monotonic()
        rc = main(["--connect", f"udpout:127.0.0.1:{v.port}", "--timeout", "2", "arm"])
        took = time.monotonic() - t0
        arms = [m for m in v.of_type("COMMAND_LONG")
                if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert rc == EXIT_UNAVAILABLE
    assert "MAV_CMD_COMPONENT_ARM_DISARM: no COMMAND_ACK from vehicle 1 within 2 s" in \
        capsys.readouterr().err
    assert took < 3.5
    # the command protocol's retries: confirmation counts up from 0
    assert [m.confirmation for m in arms] == list(range(len(arms))) and len(arms) >= 2


@pytest.mark.parametrize("argv, names", [
    (["--timeout", "-1", "status"], "argument --timeout"),
    (["--sysid", "300", "status"], "argument --sysid"),
    (["--connect", "serial:/dev/ttyS0", "status"], "--connect"),
    (["mode"], "NAME"),
    (["param", "set", "X"], "VALUE"),
    (["param", "set", "X", "abc", "--connect", "udpout:127.0.0.1:9"], "VALUE 'abc'"),
    (["param", "get", "A_NAME_LONGER_THAN_16", "--connect", "udpout:127.0.0.1:9"], "NAME"),
    (["mission", "upload", "/nonexistent.yaml"], "/nonexistent.yaml: no such file"),
    (["--signing-key", "/nonexistent", "status"], "--signing-key"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_arguments_are_one_line_naming_the_argument(capsys, argv, names):
    with pytest.raises(SystemExit) as exc:
        rc = main(argv)
        raise SystemExit(rc)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == EXIT_USAGE
    assert len(err) == 1 and names in err[0], err


def test_signing(tmp_path, capsys):
    key = bytes(range(32))
    good = tmp_path / "good.key"
    good.write_text(key.hex())
    wrong = tmp_path / "wrong.key"
    wrong.write_text(bytes(range(1, 33)).hex())
    with FakeVehicle(signing_key=key) as v:
        c = ["--connect", f"udpout:127.0.0.1:{v.port}", "--timeout", "1.5"]
        assert main(c + ["--signing-key", str(good), "arm"]) == 0
        assert v.armed
        # udpout with a wrong key: the vehicle ignores our heartbeat, nothing comes back
        assert main(c + ["--signing-key", str(wrong), "arm"]) == EXIT_UNAVAILABLE
        assert "nothing heard: a signing vehicle ignores a wrong key" in capsys.readouterr().err
        # without a key our unsigned command is ignored by the signing vehicle
        v.armed = False
        assert main(c + ["arm"]) == EXIT_UNAVAILABLE
        assert not v.armed


def test_signing_wrong_key_frames_are_dropped_and_counted():
    link = Link(parse_address("udpin:127.0.0.1:0"), signing_key=bytes(range(1, 33)))
    with link, FakeVehicle(signing_key=bytes(range(32)),
                           endpoints=[("127.0.0.1", link.local_port)]):
        with pytest.raises(LinkError, match=r"\(\d+ frames dropped: bad CRC or signature; "
                           r"check --signing-key\)"):
            link.connect(0.6)
        assert link.rejected > 0 and link.received == 0
