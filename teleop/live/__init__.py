"""The live tools: the supervisor of the three processes, ``teleop run``, and the commands that
talk to a running run (``link``) or set one up (``router``, ``secure``)."""
