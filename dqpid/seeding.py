"""One seed per run, split into independent streams per role (plant, agent) and instance.

The in-process runner and the distributed services derive their generators the same way, so a
lockstep distributed run reproduces `dqpid sim` bit for bit.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Role = Literal["agent", "plant"]
_ROLE_KEY = {"agent": 1, "plant": 2}


def stream(seed: int, role: Role, index: int = 0) -> np.random.SeedSequence:
    """The seed sequence of one service instance of a run."""
    return np.random.SeedSequence(entropy=seed, spawn_key=(_ROLE_KEY[role], index))
