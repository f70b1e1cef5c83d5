"""The slave process (the underwater arm): ``python -m slave`` (``slave.process``)."""
