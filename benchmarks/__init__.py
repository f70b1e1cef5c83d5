"""Benchmark baselines kept beside the real code (see ``teleop bench``)."""
