"""A side's controller, pure: the impedance law and its compensators (ANFIS and RBF networks,
the disturbance observer, the PID), their filters, and the safety limits."""
