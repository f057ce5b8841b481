"""The one exception root of DQPID and its specific children.

Messages name what was expected and what was found, so that a user can act on them.
"""


class DQPIDError(Exception):
    """Root of every error DQPID raises on purpose."""


class ConfigError(DQPIDError):
    """A scenario or parameter set is invalid (the message names the file and key path)."""


class CheckpointError(DQPIDError):
    """A checkpoint file is missing, corrupt, truncated or from another program/version."""


class PlantError(DQPIDError):
    """The plant was given bad input or reached a non-finite state."""


class BusError(DQPIDError):
    """A Zenoh session, key expression or peer could not be used."""


class RecordingError(DQPIDError):
    """An MCAP recording cannot be read as a DQPID run."""
