"""What the simulator and the flight software share, and nothing else.

The contracts between the two packages live here so that neither imports the
other: the YAML config loader and the airframe description
(:mod:`src_common.config`), the state, nav and actuator layouts
(:mod:`src_common.state`), the SITL wire protocol (:mod:`src_common.wire`),
the standard atmosphere (:mod:`src_common.atmosphere`), the engine's steady
map (:mod:`src_common.engine`) and the optional numba shim
(:mod:`src_common.jit`). The onboard flight software imports this package and
``flightsw``; never ``sim`` (the simulator, its tables and numba's compiled
physics stay on the ground).
"""
