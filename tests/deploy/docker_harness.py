"""The docker test's harness: a private dockerd, a base image made from Debian packages, the image.

No registry image can be pulled here, so everything is made locally:

- `Dockerd`: `dockerd` as a child process with its own data root, exec root, pid file and unix
  socket in a temporary folder; no default bridge, no iptables; the networks it makes come from
  198.19.0.0/16 (a benchmarking range, never a private one). Storage: overlay2 where the kernel
  and file system allow it (image layers and containers are not copied), else vfs. Stopped by
  its pid (SIGTERM, then SIGKILL), its folder removed.
- `base_tarball`: `debootstrap --variant=minbase --include=python3,python3-venv,python3-pip
  bookworm` from the machine's own apt mirror, packed into a tarball kept in CACHE_DIR, so a
  second run skips debootstrap. `Dockerd.import_base` makes it an image (`docker import`).
- `build_context`: a clean copy of the project (what the Dockerfile needs) plus a wheelhouse
  made on the host (`pip wheel`: containers do not trust the host's certificates for the
  package index, and the build runs with `--network none`).

Every docker command runs with DOCKER_HOST pointing at the private daemon; nothing is pulled
(`docker build --pull=false`, compose with --no-build and, for compose v2, --pull never).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CACHE_DIR = Path(os.environ.get("DQPID_DOCKER_CACHE", Path.home() / ".cache/dqpid/docker"))
SUITE = "bookworm"  # its python3 is 3.11, the project's Python
BASE_PACKAGES = ("python3", "python3-venv", "python3-pip")
BASE_TAG = "dqpid-test-base:bookworm"
POOL = "198.19.0.0/16"
STORAGE_DRIVERS = ("overlay2", "vfs")  # the first one this machine's dockerd can use
SUBNET = "198.19.42.0/24"  # the compose network of the test (inside POOL)
PATH_ENV = "PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
# What the Dockerfile reads from the build context (plus wheels/).
CONTEXT_FILES = ("Dockerfile", ".dockerignore", "pyproject.toml", "README.md", "constraints.txt")
CONTEXT_DIRS = ("dqpid", "schemas", "services", "scenarios")


def run(argv: Sequence[str], *, timeout: float, env: dict[str, str] | None = None,
        cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run a command to completion; AssertionError with its output if it fails."""
    proc = subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=cwd, check=False, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(argv)} exited with {proc.returncode}:\n"
                             f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


def apt_mirror(suite: str = SUITE) -> str:
    """The Debian mirror this machine's apt sources name for `suite` (deb822 or one-line)."""
    sources = [Path("/etc/apt/sources.list"), *sorted(Path("/etc/apt/sources.list.d").glob("*"))]
    for path in sources:
        if not path.is_file() or path.suffix not in ("", ".list", ".sources"):
            continue
        text = path.read_text(errors="replace")
        for stanza in re.split(r"\n\s*\n", text):  # deb822: URIs + Suites in one stanza
            uris = re.search(r"^URIs:\s*(\S+)", stanza, re.M)
            suites = re.search(r"^Suites:\s*(.+)$", stanza, re.M)
            if uris and suites and suite in suites.group(1).split() and "/debian" in uris[1] \
                    and "security" not in uris[1]:
                return uris.group(1)
        for line in text.splitlines():  # one-line: deb [opts] URI suite components
            m = re.match(r"\s*deb\s+(?:\[[^\]]*\]\s+)?(\S+)\s+(\S+)", line)
            if m and m.group(2) == suite and "security" not in m.group(1):
                return m.group(1)
    raise AssertionError(f"no apt source for {suite} in /etc/apt (needed by debootstrap)")


def base_tarball(work: Path) -> Path:
    """The cached minbase rootfs tarball, made with debootstrap if it is not cached yet."""
    name = f"{SUITE}-minbase-{'-'.join(BASE_PACKAGES)}.tar.gz"
    cached = CACHE_DIR / name
    if cached.is_file():
        return cached
    rootfs = work / "rootfs"
    run(["debootstrap", "--variant=minbase", f"--include={','.join(BASE_PACKAGES)}", SUITE,
         str(rootfs), apt_mirror()], timeout=1800)  # returns once debootstrap has finished
    for leftover in ("var/cache/apt/archives", "var/lib/apt/lists"):
        for p in (rootfs / leftover).glob("*"):
            if p.is_file():
                p.unlink()
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_name(cached.name + f".{os.getpid()}.tmp")
    run(["tar", "-C", str(rootfs), "--numeric-owner", "-czf", str(tmp), "."], timeout=900)
    tmp.replace(cached)  # only a complete tarball is ever cached
    shutil.rmtree(rootfs, ignore_errors=True)
    return cached


def build_context(dest: Path) -> Path:
    """A clean copy of what the image needs, with dest/wheels holding every wheel it installs."""
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "*.pyc")
    for name in CONTEXT_FILES:
        shutil.copy2(REPO / name, dest / name)
    for name in CONTEXT_DIRS:
        shutil.copytree(REPO / name, dest / name, ignore=ignore)
    run([sys.executable, "-m", "pip", "wheel", "--quiet", "-c", str(dest / "constraints.txt"),
         "--wheel-dir", str(dest / "wheels"), str(dest)], timeout=900)
    shutil.rmtree(dest / "build", ignore_errors=True)
    return dest


@dataclass
class Dockerd:
    """A private docker daemon; `env` points the docker clients at it."""

    root: Path
    proc: subprocess.Popen[bytes]

    @property
    def env(self) -> dict[str, str]:
        return {**os.environ, "DOCKER_HOST": f"unix://{self.root / 'docker.sock'}",
                "DOCKER_BUILDKIT": "0", "COMPOSE_DOCKER_CLI_BUILD": "0"}

    def docker(self, *args: str, timeout: float = 300) -> str:
        return run(["docker", *args], timeout=timeout, env=self.env).stdout

    def import_base(self, tarball: Path) -> str:
        self.docker("import", "--change", f"ENV {PATH_ENV}", str(tarball), BASE_TAG,
                    timeout=600)
        return BASE_TAG

    def build(self, context: Path, tag: str, base: str) -> None:
        self.docker("build", "--network", "none", "--pull=false", "--build-arg", f"BASE={base}",
                    "-t", tag, str(context), timeout=1800)

    def stop(self) -> None:
        """SIGTERM by pid (dockerd stops its containers and its containerd), then SIGKILL."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=30)


@contextlib.contextmanager
def dockerd() -> Iterator[Dockerd]:
    """Start a private dockerd, yield it once it answers, stop it and remove its folder."""
    problems = []
    for driver in STORAGE_DRIVERS:
        root = Path(tempfile.mkdtemp(prefix="dqpid-dockerd-"))
        daemon = _start(root, driver)
        try:
            problem = _wait_answers(daemon)
            if problem is None:
                yield daemon
                return
            problems.append(f"--storage-driver {driver}: {problem}")
        finally:
            daemon.stop()
            shutil.rmtree(root, ignore_errors=True)
    raise AssertionError("dockerd did not come up:\n" + "\n".join(problems))


def _start(root: Path, driver: str) -> Dockerd:
    with (root / "dockerd.log").open("wb") as log:  # the child keeps its own descriptor
        proc = subprocess.Popen(
            ["dockerd", "--data-root", str(root / "data"), "--exec-root", str(root / "exec"),
             "--pidfile", str(root / "dockerd.pid"), "-H", f"unix://{root / 'docker.sock'}",
             "--storage-driver", driver, "--bridge", "none", "--iptables=false",
             "--ip-masq=false", "--default-address-pool", f"base={POOL},size=24"],
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
    return Dockerd(root, proc)


def _wait_answers(daemon: Dockerd, timeout_s: float = 120) -> str | None:
    """None once the daemon answers, else what its log ends with."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and daemon.proc.poll() is None:
        probe = subprocess.run(["docker", "version"], capture_output=True, env=daemon.env,
                               timeout=30, check=False)
        if probe.returncode == 0:
            return None
        time.sleep(0.5)
    tail = (daemon.root / "dockerd.log").read_text(errors="replace")[-2000:]
    return f"exit code {daemon.proc.poll()}, log:\n{tail}"


def compose_command(env: dict[str, str]) -> list[str]:
    """`docker compose` (v2 plugin) where it exists, else the `docker-compose` program."""
    probe = subprocess.run(["docker", "compose", "version"], capture_output=True, env=env,
                           timeout=60, check=False)
    return ["docker", "compose"] if probe.returncode == 0 else ["docker-compose"]
