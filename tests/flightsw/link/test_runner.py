"""The link's runner: inline in lockstep, its own thread in real time (decided at bind)."""

import time
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as M

from flightsw.launch import UsageError
from flightsw.link.port import FakeVehicle
from flightsw.link.runner import LinkRunner, check_link_arguments


class _Hal:
    def __init__(self):
        self.lockstep = True  # as a SITL HAL before it hears the simulator's mode
        self.t0 = time.monotonic()

    def time_s(self):
        return time.monotonic() - self.t0


class _Exe:
    def __init__(self):
        self.bound = {}

    def bind(self, name, fn, reset=None):
        self.bound[name] = fn


def _runner(hal):
    cfg = check_link_arguments(SimpleNamespace(link_port=0, gcs=["127.0.0.1:9"]))
    fake = FakeVehicle(auto_complete=True)
    app = SimpleNamespace(attach_link=lambda sysid: fake)
    return LinkRunner(app, hal, cfg)


def test_real_time_is_decided_at_bind_and_runs_a_thread_that_answers_at_once():
    hal = _Hal()
    r = _runner(hal)
    hal.lockstep = False  # the simulator said: real time
    exe = _Exe()
    r.bind(exe)
    try:
        assert not r.inline and r._thread.is_alive()
        exe.bound["link"](hal.time_s())  # the executive's task: only checks the thread
        # a command is answered by the thread with nothing else polling
        import socket

        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
        mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        port = r.service.address[1]
        s.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1, 0, 0, 0, 0, 0, 0).pack(mav),
                 ("127.0.0.1", port))
        ack = None
        t_end = time.monotonic() + 2.0
        while ack is None and time.monotonic() < t_end:
            data, _ = s.recvfrom(65536)
            for m in M.MAVLink(None).parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK":
                    ack = m
        s.close()
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    finally:
        r.close()
    assert not r._thread.is_alive()


def test_lockstep_polls_inline_and_starts_no_thread():
    hal = _Hal()
    r = _runner(hal)
    exe = _Exe()
    r.bind(exe)
    try:
        assert r.inline and r._thread is None
        exe.bound["link"](0.0)
        assert r.service.stats()["polls"] == 1
    finally:
        r.close()


@pytest.mark.parametrize("bad", ["localhost", "127.0.0.1:0", "127.0.0.1:70000", ":14550"])
def test_a_bad_gcs_argument_names_it(bad):
    with pytest.raises(UsageError, match="--gcs"):
        check_link_arguments(SimpleNamespace(link_port=None, gcs=[bad]))
