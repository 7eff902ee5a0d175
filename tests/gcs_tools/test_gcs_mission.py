"""mission upload / download / clear against the fake vehicle (the mission protocol as the
spec's server runs it), with home from HOME_POSITION asked for by REQUEST_MESSAGE."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from gcs_fake_vehicle import HOME, FakeVehicle
from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools.cli import EXIT_OK, EXIT_REFUSED, EXIT_USAGE, main
from src_common.mission_items import Home, mission_to_items

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "config" / "missions" / "default.yaml"


def run(v, *argv, timeout="2"):
    return main(["--connect", f"udpout:127.0.0.1:{v.port}", "--timeout", timeout, *argv])


def test_upload_download_identical(tmp_path, capsys):
    original = yaml.safe_load(DEFAULT.read_text())
    with FakeVehicle() as v:
        assert run(v, "mission", "upload", str(DEFAULT)) == EXIT_OK
        assert "mission accepted: MAV_MISSION_ACCEPTED" in capsys.readouterr().err
        # home was asked for (HOME_POSITION is not streamed by the fake)
        asked = [m.param1 for m in v.of_type("COMMAND_LONG")
                 if m.command == mavlink2.MAV_CMD_REQUEST_MESSAGE]
        assert 242.0 in asked
        # what the vehicle stored is what src_common.mission_items makes of the file
        want = mission_to_items(original, Home(*HOME))
        got = [(m.seq, m.frame, m.command, m.x, m.y) for m in v.mission]
        assert got == [(i.seq, i.frame, i.command, i.x, i.y) for i in want]
        assert [m.mission_type for m in v.of_type("MISSION_COUNT")] == [0]
        assert v.of_type("MISSION_COUNT")[0].count == len(want)

        out = tmp_path / "down.yaml"
        assert run(v, "mission", "download", str(out), "--base", str(DEFAULT)) == EXIT_OK
        assert yaml.safe_load(out.read_text()) == original
        # without --base: start and legs (the items' content), YAML on stdout
        capsys.readouterr()
        assert run(v, "mission", "download") == EXIT_OK
        plain = yaml.safe_load(capsys.readouterr().out)
        assert plain["start"] == original["start"] and plain["legs"] == original["legs"]
        # the spec's end of a download: our MISSION_ACK ACCEPTED, mission type MISSION
        acks = v.of_type("MISSION_ACK")
        assert acks and acks[-1].type == mavlink2.MAV_MISSION_ACCEPTED and \
            acks[-1].mission_type == 0


def test_upload_survives_lost_messages(capsys):
    # the first MISSION_COUNT and the first MISSION_ITEM_INT are lost: the count is resent
    # after our timeout, the item re-requested by the vehicle
    with FakeVehicle(drop_mission_counts=1, drop_mission_items=1) as v:
        assert run(v, "mission", "upload", str(DEFAULT), timeout="4") == EXIT_OK
        assert len(v.of_type("MISSION_COUNT")) == 2
        assert [m.seq for m in v.of_type("MISSION_ITEM_INT")].count(0) == 2
        assert len(v.mission) == len(mission_to_items(yaml.safe_load(DEFAULT.read_text()),
                                                      Home(*HOME)))


def test_rejected_upload_keeps_the_old_mission(capsys):
    with FakeVehicle() as v:
        assert run(v, "mission", "upload", str(DEFAULT)) == EXIT_OK
        old = list(v.mission)
        v.reject_mission = "leg 2: descent below min_altitude_m"
        thesis = ROOT / "config" / "missions" / "thesis_turn.yaml"
        assert run(v, "mission", "upload", str(thesis)) == EXIT_REFUSED
        assert ("mission upload: the vehicle refused: MAV_MISSION_INVALID (leg 2: descent below "
                "min_altitude_m)") in capsys.readouterr().err
        assert v.mission == old


def test_clear_and_empty_download(capsys):
    with FakeVehicle() as v:
        assert run(v, "mission", "upload", str(DEFAULT)) == EXIT_OK
        assert run(v, "mission", "clear") == EXIT_OK
        assert v.mission == []
        assert "mission cleared: MAV_MISSION_ACCEPTED" in capsys.readouterr().err
        assert run(v, "mission", "download") == EXIT_OK
        assert "has no mission (0 items)" in capsys.readouterr().err


def test_raw_download(capsys):
    with FakeVehicle() as v:
        assert run(v, "mission", "upload", str(DEFAULT)) == EXIT_OK
        capsys.readouterr()
        assert run(v, "mission", "download", "--raw") == EXIT_OK
        raw = yaml.safe_load(capsys.readouterr().out)
        assert [r["command"] for r in raw] == [m.command for m in v.mission]
        assert [r["seq"] for r in raw] == list(range(len(v.mission)))


@pytest.mark.parametrize("text, names", [
    ("legs: [1, 2", "not valid YAML"),
    ("- just a list", "expected a mission"),
    ("name: x\nstart: {north_m: 0, east_m: 0, altitude_m: 5000, airspeed_m_s: 140, "
     "heading_deg: 0}\nlegs:\n  - {type: hold}\n", "duration_s"),
])
def test_bad_mission_file_is_a_usage_error(tmp_path, capsys, text, names):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with FakeVehicle() as v:
        rc = run(v, "mission", "upload", str(f))
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == EXIT_USAGE
        assert str(f) in err[-1] and names in err[-1], err
        assert not v.of_type("MISSION_COUNT")
