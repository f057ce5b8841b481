"""Every wire message and the scenario configuration, as msgspec Structs (import dqpid.schemas)."""
