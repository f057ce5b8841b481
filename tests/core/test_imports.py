"""dqpid.core must stay pure: importing all of it loads no Zenoh, MuJoCo or MCAP."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import dqpid.core

MODULES = sorted(m.name for m in pkgutil.iter_modules(dqpid.core.__path__))


def test_every_module_is_listed_in_the_package_docstring() -> None:
    doc = dqpid.core.__doc__ or ""
    missing = [m for m in MODULES if f"`{m}`" not in doc]
    assert not missing, f"modules missing from dqpid/core/__init__.py docstring: {missing}"


def test_core_imports_no_io_frameworks() -> None:
    assert len(MODULES) >= 13
    code = (
        "import importlib, sys\n"
        f"for m in {MODULES!r}:\n"
        "    importlib.import_module('dqpid.core.' + m)\n"
        "bad = sorted(n for n in sys.modules if n.split('.')[0] in ('zenoh', 'mujoco', 'mcap'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "", f"dqpid.core loaded: {out.stdout.strip()}"
