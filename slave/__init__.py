"""The slave process (the underwater arm): ``python -m slave``.

Its shell is ``teleop.sideproc``; its step function is ``common.side.Side(role="slave")``."""
