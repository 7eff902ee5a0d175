"""ConfigError (and the other multi-argument errors) cross process boundaries intact
(scenario matrices and campaigns run their flights in worker processes)."""

import pickle
from concurrent.futures import ProcessPoolExecutor

import pytest

from src_common.config import ConfigError


def _raise(key: str) -> None:
    raise ConfigError("config/control/allocation.yaml", key, "must be > 0, got -1")


def test_config_error_pickles_with_its_file_and_key():
    e = pickle.loads(pickle.dumps(ConfigError("a.yaml", "stuck.persist_s", "must be > 0")))
    assert isinstance(e, ConfigError)
    assert (e.path, e.key, e.problem) == ("a.yaml", "stuck.persist_s", "must be > 0")
    assert str(e) == "a.yaml: key 'stuck.persist_s': must be > 0"


def test_the_other_multi_argument_errors_pickle_too():
    from flightsw.flightlog.format import FlightLogError
    from sim.aero.datcom import DatcomParseError
    from src_common.mission_items import MissionItemError

    for e in (MissionItemError(3, "param2", "expected > 0"),
              DatcomParseError("a.out", 12, "bad token"),
              FlightLogError("f.srclog", "truncated", 40)):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e)


def test_config_error_raised_in_a_worker_reaches_the_parent():
    with ProcessPoolExecutor(1) as pool:
        with pytest.raises(ConfigError, match=r"allocation\.yaml: key 'stuck\.x'"):
            pool.submit(_raise, "stuck.x").result()
