"""Fixtures of the network tests: `net`, test hosts made of network namespaces.

`net` yields an empty `HostNet` (a switch namespace with a bridge); the test adds its hosts.
Every process started in it and every namespace is removed afterwards, whatever the test did.
Namespaces need root and iproute2: in CI (DQPID_FORBID_SKIPS=1) their absence FAILS the test
with the reason; elsewhere the test is skipped with it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from tests.network.netns import HostNet, NetnsUnavailable


@pytest.fixture
def net() -> Iterator[HostNet]:
    try:
        hosts = HostNet()
    except NetnsUnavailable as exc:
        why = (f"network namespaces cannot be made here ({exc}); tests/network needs root "
               f"(CAP_NET_ADMIN) and iproute2's `ip`")
        if os.environ.get("DQPID_FORBID_SKIPS") == "1":
            pytest.fail(why)
        pytest.skip(why)
    try:
        yield hosts
    finally:
        hosts.close()
