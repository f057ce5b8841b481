"""The layers point one way: the library imports no service, and services import no simulator.

Checked on the source (every import statement, also those inside functions), so a lazy import
cannot hide an upward arrow. `dqpid.cli` and `dqpid.bench` sit above the services (they start
them) and are the only library modules allowed to name them.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ABOVE_SERVICES = ("dqpid/cli.py", "dqpid/cli_run.py", "dqpid/__main__.py", "dqpid/bench/")


def imported_modules(path: Path) -> Iterator[str]:
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def sources(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_the_library_imports_no_service() -> None:
    files = [p for p in sources("dqpid")
             if not str(p.relative_to(ROOT)).startswith(ABOVE_SERVICES)]
    assert len(files) > 40
    upward = [f"{p.relative_to(ROOT)}: {m}" for p in files for m in imported_modules(p)
              if m == "dqpid.services" or m.startswith("dqpid.services.")]
    assert upward == []


def test_no_service_imports_mujoco() -> None:
    files = sources("services")
    assert len(files) > 20
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in files for m in imported_modules(p)
           if m.split(".")[0] == "mujoco"]
    assert bad == []


def test_the_schemas_import_no_plant_or_service() -> None:
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in sources("schemas") for m in imported_modules(p)
           if m.startswith(("dqpid.plants", "dqpid.services", "dqpid.bus"))]
    assert bad == []


def test_every_package_of_the_tree_is_in_the_distribution() -> None:
    """A package left out of pyproject's list installs from a checkout (editable) but is
    missing from a wheel, e.g. in the Docker image."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    roots = {"dqpid": "dqpid", "schemas": "dqpid.schemas", "services": "dqpid.services"}
    found = set()
    for folder, name in roots.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((name, *rel)))
    assert found - listed == set()
