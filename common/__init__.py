"""Pure deterministic core of the teleoperation testbed: no clock, no sockets, no Rerun."""
