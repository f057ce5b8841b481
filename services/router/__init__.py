"""A Zenoh router as a DQPID service, for machines where zenohd cannot be installed."""
