"""The master process (operator side): ``python -m master``.

Its shell is ``teleop.sideproc``; its step function is ``common.side.Side(role="master")``."""
