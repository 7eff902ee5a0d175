"""arm, disarm, mode and param against the fake vehicle: MAV_RESULT names, reasons, exit codes,
the PX4 mode numbers on the wire, parameter encodings and recovery of missing indices."""

from __future__ import annotations

import json
import struct

import pytest
from gcs_fake_vehicle import FakeVehicle
from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools import params
from gcs_tools.cli import EXIT_OK, EXIT_REFUSED, main


@pytest.fixture
def vehicle():
    with FakeVehicle() as v:
        yield v


def run(v, *argv):
    return main(["--connect", f"udpout:127.0.0.1:{v.port}", "--timeout", "2", *argv])


def test_arm_disarm_refused_in_air_forced(vehicle, capsys):
    assert run(vehicle, "arm") == EXIT_OK
    assert vehicle.armed
    assert "MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_ACCEPTED" in capsys.readouterr().err
    assert run(vehicle, "disarm") == EXIT_REFUSED
    err = capsys.readouterr().err
    assert ("MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_DENIED "
            "(disarm refused: in air (force to disarm))") in err
    assert vehicle.armed
    assert run(vehicle, "disarm", "--force") == EXIT_OK
    assert not vehicle.armed
    sent = [(m.param1, m.param2) for m in vehicle.of_type("COMMAND_LONG")
            if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert sent == [(1.0, 0.0), (0.0, 0.0), (0.0, 21196.0)]


def test_mode_sends_px4_custom_modes(vehicle, capsys):
    # PX4 px4_custom_mode.h: AUTO = 4, LOITER = 3, MISSION = 4; TERMINATION = 10
    assert run(vehicle, "mode", "hold") == EXIT_REFUSED  # disarmed: the fake says arm first
    assert "MAV_RESULT_TEMPORARILY_REJECTED (arm first)" in capsys.readouterr().err
    assert run(vehicle, "arm") == EXIT_OK
    assert run(vehicle, "mode", "mission") == EXIT_OK
    assert vehicle.mode == (4, 4)
    assert "mode now mission (AUTO.MISSION)" in capsys.readouterr().err
    assert run(vehicle, "mode", "AUTO.LOITER") == EXIT_OK
    assert vehicle.mode == (4, 3)
    assert run(vehicle, "mode", "terminate") == EXIT_OK
    assert vehicle.mode == (10, 0)
    assert run(vehicle, "mode", "rtl") == EXIT_REFUSED  # a PX4 mode this vehicle lacks
    assert "MAV_RESULT_DENIED (mode (4, 5) not available)" in capsys.readouterr().err
    sets = [(m.param1, m.param2, m.param3) for m in vehicle.of_type("COMMAND_LONG")
            if m.command == mavlink2.MAV_CMD_DO_SET_MODE]
    flag = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert sets == [(flag, 4, 3), (flag, 4, 4), (flag, 4, 3), (flag, 10, 0), (flag, 4, 5)]


def test_in_progress_then_ack_and_retry_after_loss(capsys):
    with FakeVehicle(ack_in_progress=True) as v:
        assert run(v, "arm") == EXIT_OK
        assert len(v.of_type("COMMAND_LONG")) == 1  # IN_PROGRESS: waited, not resent
    with FakeVehicle(drop_commands=1) as v:
        assert run(v, "arm") == EXIT_OK
        assert [m.confirmation for m in v.of_type("COMMAND_LONG")] == [0, 1]


@pytest.mark.parametrize("bytewise", [True, False])
def test_param_list_get_set(capsys, bytewise):
    with FakeVehicle(bytewise=bytewise, drop_param_indices={1, 4}) as v:
        assert run(v, "param", "list", "--json") == EXIT_OK
        got = json.loads(capsys.readouterr().out)
        assert got == {"LQ_Q_ALT": 1.5, "LQ_R_ELEV": 0.25, "NAV_TIMEOUT_MS": 500,
                       "SR_ATTITUDE_HZ": 10.0, "TRIM_RUDDER_DEG": -0.5, "FS_ACTION": 2}
        assert isinstance(got["NAV_TIMEOUT_MS"], int)
        # the two indices left out were asked for by index
        reads = {m.param_index for m in v.of_type("PARAM_REQUEST_READ")}
        assert {1, 4} <= reads
        assert run(v, "param", "get", "NAV_TIMEOUT_MS") == EXIT_OK
        assert capsys.readouterr().out.strip() == "NAV_TIMEOUT_MS = 500 (int32)"
        assert run(v, "param", "set", "NAV_TIMEOUT_MS", "750") == EXIT_OK
        assert v.params["NAV_TIMEOUT_MS"].value == 750
        ps = v.of_type("PARAM_SET")[-1]
        assert ps.param_type == mavlink2.MAV_PARAM_TYPE_INT32
        expect = struct.unpack("<f", struct.pack("<i", 750))[0] if bytewise else 750.0
        assert ps.param_value == expect
        assert run(v, "param", "set", "LQ_R_ELEV", "0.3") == EXIT_OK
        assert v.params["LQ_R_ELEV"].value == pytest.approx(0.3, rel=1e-7)
        assert "LQ_R_ELEV: 0.25 -> 0.300000012" in capsys.readouterr().err
        # out of range: the vehicle keeps its value and says why
        assert run(v, "param", "set", "LQ_Q_ALT", "1000") == EXIT_REFUSED
        assert ("LQ_Q_ALT: refused, the vehicle kept 1.5 (LQ_Q_ALT: 1000.0 out of range "
                "[0.0, 100.0])") in capsys.readouterr().err
        # a fraction for an integer parameter is a usage error, nothing sent
        n = len(v.of_type("PARAM_SET"))
        assert run(v, "param", "set", "FS_ACTION", "1.5") == 2
        assert "VALUE for FS_ACTION: 1.5 is not an integer" in capsys.readouterr().err
        assert len(v.of_type("PARAM_SET")) == n


def test_param_unknown_name_times_out(capsys):
    with FakeVehicle() as v:
        assert main(["--connect", f"udpout:127.0.0.1:{v.port}", "--timeout", "1",
                     "param", "get", "NO_SUCH"]) == 3
        assert "parameter 'NO_SUCH': no answer from vehicle 1 within 1 s" in \
            capsys.readouterr().err


def test_value_encodings_against_struct():
    i32 = mavlink2.MAV_PARAM_TYPE_INT32
    raw = params.encode_value(-2, i32, bytewise=True)
    assert struct.pack("<f", raw) == struct.pack("<i", -2)
    assert params.decode_value(raw, i32, bytewise=True) == -2
    assert params.encode_value(-2, i32, bytewise=False) == -2.0
    assert params.decode_value(-2.0, i32, bytewise=False) == -2
    u8 = mavlink2.MAV_PARAM_TYPE_UINT8
    assert struct.pack("<f", params.encode_value(200, u8, True))[:1] == bytes([200])
    with pytest.raises(ValueError, match="outside"):
        params.encode_value(300, u8, True)
