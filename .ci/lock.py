#!/usr/bin/env python3
"""The lock (constraints.txt): exact versions of everything `make` installs into .venv.

    python3 .ci/lock.py write [--upgrade NAME ...|--upgrade all]   # what `make lock` runs
    .venv/bin/python .ci/lock.py check                              # what `make lock-check` runs

`write` builds a throwaway venv the way the Makefile builds .venv (pip, setuptools and wheel
first, then the package with the extras `make` installs, without build isolation) and writes
its `pip freeze --all`, the package itself left out. Pins already in the lock are kept
(passed as constraints) unless named by --upgrade; `--upgrade all` resolves everything afresh
to the newest versions pyproject's ranges allow. Packages pyproject no longer needs drop out.

`check` needs no network and gives the same answer every day: every requirement of pyproject
(dependencies, the extras `make` installs, the build system's) is pinned in the lock at a
version its range admits, and the running environment holds exactly the lock's packages at
the lock's versions; and the versions a published benchmark page (docs/*.json) names are the
lock's. Exit status 1 with one line per difference otherwise.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import tomllib
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "constraints.txt"
PYPROJECT = ROOT / "pyproject.toml"
PROJECT = "dqpid"
# The extras `make` installs (its `pip install -e ".[dev]"`). `dev` includes gymnasium (the
# `gym` extra), so the tests run the registered envs through Gymnasium's own checker.
EXTRAS = ("dev",)
BOOTSTRAP = ("pip", "setuptools", "wheel")
HEADER = """\
# Exact versions of everything `make` installs into .venv: pip freeze --all of a venv built
# from pyproject.toml's ranges by `pip install -e ".[{extras}]"`, the package itself left out.
# Written by `make lock`; do not edit by hand. `make` installs with `-c constraints.txt`,
# and CI (`make lock-check`) fails when .venv or pyproject.toml disagree with it.
# The versions docs/benchmarks.md names were measured with these pins (lock-check compares).
"""
# The bench page `make bench` keeps current; the other docs/benchmarks-*.md are experiments
# under other machine settings (docs/latency.md), each naming the versions it ran with.
CURRENT_PAGES = ("benchmarks.json",)


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path = LOCK) -> dict[str, tuple[str, str]]:
    """canonical name -> (name as written, version)."""
    pins: dict[str, tuple[str, str]] = {}
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        if not sep or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name) or not version:
            raise SystemExit(f"{path.name}:{n}: not NAME==VERSION: {raw!r}")
        if canonical(name) in pins:
            raise SystemExit(f"{path.name}:{n}: {name} pinned twice")
        pins[canonical(name)] = (name, version)
    return pins


def freeze(python: Path | str) -> dict[str, tuple[str, str]]:
    """What an environment holds, as the lock would write it (editables left out)."""
    out = subprocess.run([str(python), "-m", "pip", "freeze", "--all", "--exclude-editable"],
                         check=True, capture_output=True, text=True).stdout
    pins: dict[str, tuple[str, str]] = {}
    for raw in out.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        if not sep:  # a direct URL or path install: never what the lock describes
            pins[canonical(line.split()[0])] = (line, "")
            continue
        if canonical(name) != PROJECT:
            pins[canonical(name)] = (name, version)
    return pins


def requirements() -> list[str]:
    """Every requirement string pyproject gives for what `make` installs."""
    meta = tomllib.loads(PYPROJECT.read_text())
    reqs = list(meta["build-system"]["requires"]) + list(meta["project"]["dependencies"])
    for extra in EXTRAS:
        reqs += meta["project"]["optional-dependencies"][extra]
    return reqs


def write(upgrade: list[str]) -> int:
    before = read_lock() if LOCK.exists() else {}
    released = set(before) if "all" in upgrade else {canonical(u) for u in upgrade}
    held = {k: v for k, v in before.items() if k not in released}
    with tempfile.TemporaryDirectory(prefix="dqpid-lock-") as tmp:
        env = Path(tmp) / "venv"
        venv.create(env, with_pip=True)
        py = env / "bin" / "python"
        constraints = Path(tmp) / "held.txt"
        constraints.write_text("".join(f"{name}=={v}\n" for name, v in held.values()))
        pip = [str(py), "-m", "pip", "install", "-q", "-c", str(constraints)]
        subprocess.run([*pip, "--upgrade", *BOOTSTRAP], check=True)
        subprocess.run([*pip, "--no-build-isolation", "-e", f".[{','.join(EXTRAS)}]"],
                       check=True, cwd=ROOT)
        pins = freeze(py)
    bad = [name for name, v in pins.values() if not v]
    if bad:
        raise SystemExit(f"not installed from the index: {', '.join(bad)}")
    lines = [f"{name}=={v}" for _, (name, v) in sorted(pins.items())]
    LOCK.write_text(HEADER.format(extras=",".join(EXTRAS)) + "\n".join(lines) + "\n")
    news = [f"{n}=={v}" for k, (n, v) in sorted(pins.items()) if k not in before]
    changed = [f"{n} {before[k][1]} -> {v}" for k, (n, v) in sorted(pins.items())
               if k in before and before[k][1] != v]
    gone = [before[k][0] for k in sorted(before) if k not in pins]
    print(f"{LOCK.name}: {len(pins)} packages"
          + "".join(f"; {what}: {', '.join(items)}" for what, items in
                    (("new", news), ("changed", changed), ("dropped", gone)) if items))
    return 0


def check() -> int:
    from packaging.requirements import Requirement  # in the lock (pytest, matplotlib)

    problems: list[str] = []
    lock = read_lock()
    for text in requirements():
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate():
            continue
        pin = lock.get(canonical(req.name))
        if pin is None:
            problems.append(f"pyproject requires {text!r}; the lock has no {req.name}")
        elif not req.specifier.contains(pin[1], prereleases=True):
            problems.append(f"pyproject requires {text!r}; the lock pins {pin[1]}")
    have = freeze(sys.executable)
    for key, (name, version) in sorted(have.items()):
        if key not in lock:
            problems.append(f"{name}=={version} is installed, not in the lock")
        elif lock[key][1] != version:
            problems.append(f"{name}: the lock pins {lock[key][1]}, installed is {version}")
    problems += [f"{name}=={version} is in the lock, not installed"
                 for key, (name, version) in sorted(lock.items()) if key not in have]
    env_problems = len(problems)
    for page in (ROOT / "docs" / name for name in CURRENT_PAGES):
        named = json.loads(page.read_text()).get("machine", {}).get("versions", {})
        for dist, version in sorted(named.items()):
            pinned = lock.get(canonical(dist), ("", "absent"))[1]
            if version != pinned:
                problems.append(f"docs/{page.name} was measured with {dist} {version}, the "
                                f"lock pins {pinned}: measure it again "
                                f"(make bench BENCH_OUT=docs/{page.stem})")
    for p in problems:
        print(f"lock-check: {p}", file=sys.stderr)
    if problems:
        if env_problems:
            print("lock-check: after changing pyproject.toml's requirements run `make lock`; "
                  "a .venv changed by hand is rebuilt by `rm .venv/.installed; make lock-check`",
                  file=sys.stderr)
        return 1
    print(f"lock-check: {LOCK.name} is current ({len(lock)} packages, all installed as pinned)")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="resolve and write constraints.txt")
    w.add_argument("--upgrade", nargs="*", default=[], metavar="NAME",
                   help="release these pins (or 'all') and take the newest allowed versions")
    sub.add_parser("check", help="compare pyproject.toml and this environment with the lock")
    args = ap.parse_args()
    return write(args.upgrade) if args.cmd == "write" else check()


if __name__ == "__main__":
    sys.exit(main())
