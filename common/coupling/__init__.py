"""How the sides are coupled through the channel, pure: the architectures (one module each),
the slave's environment, the operator's force, the planned path, and passivity."""
