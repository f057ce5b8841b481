"""The one exception root of DQPID and its specific children.

Messages name what was expected and what was found, so that a user can act on them.
"""


class DQPIDError(Exception):
    """Root of every error DQPID raises on purpose."""


class ConfigError(DQPIDError):
    """A scenario or parameter set is invalid (the message names the file and key path)."""


class OutputError(DQPIDError):
    """A file or folder could not be written (a full disk, a read-only file system,
    permissions): a fault of the machine, not of the input (`dqpid` exits with code 1)."""


def output_error(path: object, exc: OSError, what: str = "cannot write") -> OutputError:
    """OutputError "PATH: cannot write: No space left on device" of an OSError."""
    return OutputError(f"{path}: {what}: {exc.strerror or exc}")


class CheckpointError(DQPIDError):
    """A checkpoint file is missing, corrupt, truncated or from another program/version."""


class PlantError(DQPIDError):
    """The plant was given bad input or reached a non-finite state."""


class MismatchError(DQPIDError):
    """Two parts of a run do not fit each other (a plant that speaks another layout than the
    scenario): restarting either cannot mend it, so the run stops with this one line."""


class BusError(DQPIDError):
    """A Zenoh session, key expression or peer could not be used."""


class RecordingError(DQPIDError):
    """An MCAP recording cannot be read as a DQPID run."""


class MessageError(DQPIDError):
    """A wire message was rejected at the edge; `reason` says why.

    reason is one of: malformed (not a decodable message), wrong_type (a valid message of another
    type than expected), non_finite (a NaN or infinity), oversized (too many bytes or items),
    out_of_range (a value outside its declared bounds, pattern or choices).
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ReplayError(DQPIDError):
    """The replay service's segment files cannot be used (not ours, or used out of order)."""


class LearnerError(DQPIDError):
    """The learner's API was used out of order (e.g. learn() without a pending act())."""


class LiveViewError(DQPIDError):
    """The live view could not serve (e.g. its port is taken)."""


class Stopped(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt, so that one path stops an
    in-process run and keeps what ran (`dqpid sim` installs the handler)."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def stop_signal(exc: KeyboardInterrupt) -> str:
    """The signal a KeyboardInterrupt stands for: SIGINT unless a handler said otherwise."""
    return exc.signame if isinstance(exc, Stopped) else "SIGINT"
