"""Seals: proof that a message on the bus comes from one of the run's own processes.

`dqpid run` makes a fresh secret for every run and hands it to the processes it starts in
their environment ($DQPID_RUN_TOKEN, never on a command line, where `ps` shows it to every
local user), and to remote learners in the run folder's credentials.json. A seal is a
truncated HMAC-SHA256 of a sample's key and payload under that secret, sent as the sample's
Zenoh attachment. The keys whose forgery would end or drive a run are sealed: the run's
control (start/stop, from the supervisor), the services' lifecycles ("done", "failed"), the
lockstep exchange (StepResults, GainCommands), the agents' statuses (the run's progress) and
their replay queries (which store transitions).
A receiver that holds the secret drops, and counts as "unsealed", a sample without a valid
seal. Zenoh gives a subscriber no proof of who sent a sample (its source info is whatever
the sender wrote), so this holds even on an open bus (`dqpid run --insecure`), where anyone
may publish; seals stop forgery by anyone outside the run, not by the run's own processes
(those are kept to their own keys by the access rules, see `dqpid.bus.roles`).
"""

from __future__ import annotations

import hashlib
import hmac
import os

from dqpid.errors import BusError

RUN_TOKEN_ENV = "DQPID_RUN_TOKEN"
SEAL_BYTES = 16  # 128 bits of HMAC-SHA256: forging one is a 2**-128 guess
TOKEN_BYTES = 32


class Seal:
    """Seals and checks samples with one run's secret."""

    def __init__(self, token: bytes) -> None:
        if len(token) < 16:
            raise BusError(f"a run token needs at least 16 bytes, got {len(token)}")
        self._token = token

    @classmethod
    def new(cls) -> Seal:
        """A seal with a fresh random secret (one per run)."""
        return cls(os.urandom(TOKEN_BYTES))

    @classmethod
    def from_hex(cls, text: str, where: str = f"${RUN_TOKEN_ENV}") -> Seal:
        try:
            return cls(bytes.fromhex(text.strip()))
        except ValueError:
            raise BusError(f"{where}: expected the run token as hex digits") from None

    def hex(self) -> str:
        return self._token.hex()

    def of(self, key: str, payload: bytes) -> bytes:
        """The seal of `payload` on `key` (binding the key: a seal cannot move to another)."""
        mac = hmac.new(self._token, key.encode() + b"\0" + payload, hashlib.sha256)
        return mac.digest()[:SEAL_BYTES]

    def check(self, key: str, payload: bytes, attachment: bytes | None) -> bool:
        """Whether `attachment` is the seal of `payload` on `key`."""
        return attachment is not None and hmac.compare_digest(self.of(key, payload), attachment)


def env_seal() -> Seal | None:
    """The run's seal from $DQPID_RUN_TOKEN (None when unset: nothing is sealed or checked)."""
    text = os.environ.get(RUN_TOKEN_ENV, "")
    return Seal.from_hex(text) if text else None
