"""``uavf identify``: fly short acceleration steps on an autopilot, record them, fit the built-in vehicle to them.

:mod:`.program` (the step sequence, pure), :mod:`.record` (flying it through the adapter, the recording file),
:mod:`.fit` (replaying a recording's setpoints into the built-in multicopter model and fitting its lag, delay,
jerk limit and gains), :mod:`.cmd_identify` (the command).  docs/sitl.md has the method and the results.
"""
