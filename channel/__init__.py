"""The channel process (the delaying network): ``python -m channel`` (``channel.process``)."""
