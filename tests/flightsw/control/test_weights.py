"""Weight sets: a bad allocation variant names the key in lq.yaml, not later."""

from __future__ import annotations

import dataclasses

import pytest

from flightsw.control.weights import load_weights
from src_common.config import ConfigError, config_dir


def test_unknown_allocation_variant_names_the_weight_set_key(tmp_path):
    text = (config_dir() / "control" / "lq.yaml").read_text()
    old = "allocation_variant: flap-secondary"
    assert old in text
    p = tmp_path / "lq.yaml"
    p.write_text(text.replace(old, "allocation_variant: flap-secondry"))
    with pytest.raises(ConfigError) as exc:
        load_weights("ours-gust", p)
    assert exc.value.key == "sets.ours-gust.allocation_variant" and str(p) in str(exc.value)
    assert "flap-secondary" in str(exc.value)  # the ones there are


def test_allocation_inputs_the_controller_cannot_fill_are_a_config_error(monkeypatch):
    import flightsw.control.allocation as allocation
    import flightsw.control.lq_alloc as lq_alloc
    from flightsw.control.chain import ControlChain
    from flightsw.guidance import load_mission
    from flightsw.scenario import load_scenario, schedule_for
    from src_common.config import load_airframe

    real = allocation.load_allocation_config

    def no_throttle(name_or_path="allocation", variant=None):
        # the LQ commands the throttle: an allocation without it cannot carry that
        cfg = real(name_or_path, variant)
        return dataclasses.replace(cfg, inputs=tuple(n for n in cfg.inputs if n != "throttle"))

    monkeypatch.setattr(lq_alloc, "load_allocation_config", no_throttle)
    scn = load_scenario("hold")
    af = load_airframe(scn.airframe)
    sched = schedule_for(af, "lq-alloc", scn.weights["lq-alloc"], scn.schedule_alts,
                         scn.schedule_machs, scn.dt)
    with pytest.raises(ConfigError) as exc:
        ControlChain(af, sched, load_mission(scn.mission))
    assert exc.value.key == "variants.flap-secondary.inputs"
    assert "allocation.yaml" in str(exc.value) and "throttle" in str(exc.value)


def test_anti_windup_is_per_channel():
    # unmet lift holds the altitude integrator, unmet yaw the cross-track one;
    # below 1 % of an axis' typical magnitude (config/control/allocation.yaml)
    # nothing is held
    import numpy as np

    from flightsw.control.allocation import load_allocation_config
    from flightsw.control.chain import ControlChain
    from flightsw.guidance import load_mission
    from flightsw.scenario import load_scenario, schedule_for
    from src_common.config import load_airframe

    scn = load_scenario("hold")
    af = load_airframe(scn.airframe)
    sched = schedule_for(af, "lq-alloc", scn.weights["lq-alloc"], scn.schedule_alts,
                         scn.schedule_machs, scn.dt)
    ctrl = ControlChain(af, sched, load_mission(scn.mission)).ctrl
    cfg = load_allocation_config()
    typical = {a: 1.0 / w for a, w in zip(cfg.axes, cfg.axis_weight, strict=True)}
    for axis, lon, lat in (("Z", True, False), ("M", True, False), ("X", True, False),
                           ("N", False, True), ("L", False, True), ("Y", False, True)):
        unmet = np.zeros(6)
        unmet[cfg.axes.index(axis)] = 0.02 * typical[axis]
        ctrl._unmet_flags(unmet)
        assert (ctrl.hold_lon, ctrl.hold_lat, ctrl.saturated) == (lon, lat, True), axis
        unmet[cfg.axes.index(axis)] = 0.005 * typical[axis]
        ctrl._unmet_flags(unmet)
        assert not (ctrl.hold_lon or ctrl.hold_lat or ctrl.saturated), axis
