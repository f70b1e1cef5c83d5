"""The process runtime: Zenoh sessions, the run's clock and origin, topics, trace files, the
live Rerun log, config files, and the side loop master and slave share. Not pure: it
reads clocks, opens sockets and files."""
