"""What the bench ran on, and how busy the machine was with other work meanwhile.

`CpuMeter` compares the machine's busy CPU time (/proc/stat) with this process's own and its
waited-for children's (`os.times`) over the bench: the difference, per wall second, is how
many cores other processes kept busy (0 on an idle machine). The bench's helper processes are
all waited for, so their CPU counts as the bench's own.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

DISTRIBUTIONS = ("numpy", "mujoco", "eclipse-zenoh", "msgspec", "mcap", "zstandard")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


CPUIDLE = Path("/sys/devices/system/cpu/cpuidle")
HALTPOLL = Path("/sys/module/haltpoll/parameters/guest_halt_poll_ns")


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except OSError:
        return None


def idle_info() -> dict[str, Any]:
    """How idle cores wait: the cpuidle driver and governor, and on a KVM guest with the
    haltpoll driver how long an idle vCPU polls before it halts (0: it halts at once, and
    waking it costs the host a VM entry; wake-ups between services pay that each time)."""
    poll = _read(HALTPOLL)
    return {"driver": _read(CPUIDLE / "current_driver"),
            "governor": _read(CPUIDLE / "current_governor_ro") or _read(CPUIDLE
                                                                         / "current_governor"),
            "guest_halt_poll_ns": int(poll) if poll is not None and poll.isdigit() else None}


def machine_info() -> dict[str, Any]:
    versions = {}
    for dist in DISTRIBUTIONS:
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = "absent"
    return {
        "cpu": cpu_model(), "cores": os.cpu_count() or 0,
        "usable_cores": len(os.sched_getaffinity(0)),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "kernel": platform.release(), "versions": versions, "idle": idle_info(),
    }


def _machine_busy_s() -> float:
    """Busy CPU seconds of the whole machine since boot (every state but idle and iowait)."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    ticks = [int(v) for v in fields]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@dataclass
class CpuMeter:
    """Other processes' CPU use while the bench runs (start at construction, read `report`)."""

    wall0: float = field(default_factory=time.monotonic)
    machine0: float = field(default_factory=_machine_busy_s)
    own0: float = field(default_factory=_own_cpu_s)
    load0: tuple[float, float, float] = field(default_factory=os.getloadavg)

    def report(self) -> dict[str, Any]:
        wall = time.monotonic() - self.wall0
        machine = _machine_busy_s() - self.machine0
        own = _own_cpu_s() - self.own0
        return {
            "wall_s": wall, "own_cpu_s": own,
            "other_cores_busy": max(0.0, machine - own) / wall if wall > 0 else 0.0,
            "loadavg_start": list(self.load0), "loadavg_end": list(os.getloadavg()),
        }
