"""The vehicle's MAVLink ground link (issue 10); docs/link.md.

:class:`~flightsw.link.service.LinkService` is the one object the executive
polls; it owns the UDP transport (:mod:`.transport`), the telemetry streams
(:mod:`.streams`), the command handler (:mod:`.commands`) and the mission and
parameter services, and talks to the vehicle only through a
:class:`~flightsw.link.port.VehiclePort`.
"""
