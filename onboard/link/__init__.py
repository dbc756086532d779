"""Ground link of the onboard process and the ground station (issue 6, paper Sec. IV-F).

Small modules, one concern each; all but :mod:`~onboard.link.transport` are sans-IO:

* :mod:`~onboard.link.transport` -- the serial port (real RS232 or a ``uavf link`` pty).
* :mod:`~onboard.link.keys` -- the 32-byte MAVLink 2 signing key file.
* :mod:`~onboard.link.codec` -- MAVLink 2 framing with the project dialect, signing policy, counters.
* :mod:`~onboard.link.mapcodec` -- map content <-> bytes.
* :mod:`~onboard.link.mapsync` -- reliable, versioned, atomic map transfer.
* :mod:`~onboard.link.scheduler` -- byte budget and priorities of the 11,520 B/s link.

See ``docs/groundlink.md``.
"""

__all__: list[str] = []
