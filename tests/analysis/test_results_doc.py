"""docs/results.md is what its data renders to, with the pages other commands measured as they
are now: a page measured again (docs/warm-start.md, docs/fleet.md, ...) is in it too."""

from __future__ import annotations

import json
from pathlib import Path

from dqpid.analysis.results_doc import render

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_results_md_is_its_json_rendered_with_the_current_pages() -> None:
    data = json.loads((DOCS / "results.json").read_text())
    assert render(data, DOCS) + "\n" == (DOCS / "results.md").read_text(), (
        "docs/results.md is stale: python -m dqpid.analysis.results_doc --render-only")


def test_it_names_only_the_variants_it_measured() -> None:
    data = json.loads((DOCS / "results.json").read_text())
    lines = render(data, DOCS).splitlines()
    variants = next(line for line in lines if line.startswith("Variants: "))
    measured = {v for agg in data["standard"].values() for v in agg}
    named = {part.split("`")[1] for part in variants[len("Variants: "):].split("; ")}
    assert named == measured
