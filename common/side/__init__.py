"""One side's step, pure: its state and log layouts, the compiled tick (control, packet, plant,
divergence) and the ``Side`` handle the processes and the stepped simulator drive."""
