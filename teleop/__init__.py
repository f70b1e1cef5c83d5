"""Command-line shell of the testbed: ``teleop sim``, ``teleop config``, ``teleop bench``."""
