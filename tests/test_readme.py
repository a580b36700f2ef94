"""The README and docs/: generated parts current, links alive, no pointer to a missing file."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.params import PARAMETERS, README_BEGIN, README_END, markdown_table

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS))
import update as docs_update  # noqa: E402  (docs/update.py, the generator)


def test_parameter_table_is_the_generated_one() -> None:
    text = (DOCS / "parameters.md").read_text(encoding="utf-8")
    begin, end = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    assert text[begin:end].strip() == markdown_table().strip(), (
        "docs/parameters.md is stale: python docs/update.py"
    )
    for spec in PARAMETERS:
        assert f"`{spec.name}`" in text


def test_config_tables_are_the_generated_ones() -> None:
    """Generated from the config dataclasses' fields, so every key of both files is there."""
    text = (DOCS / "configs.md").read_text(encoding="utf-8")
    for name, body in docs_update.generated().items():
        assert docs_update.current(text, name) == body.strip(), (
            "docs/configs.md is stale: python docs/update.py"
        )
    assert "`mag_declination_deg`" in text and "`capacity_mah`" in text


def test_readme_leads_with_the_two_commands() -> None:
    head = README.read_text(encoding="utf-8")[:600]
    assert "make run" in head and "make test" in head


@pytest.mark.parametrize("page", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.name)
def test_every_local_link_leads_to_a_file_and_none_to_contract_md(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert "CONTRACT.md" not in text  # not in the repository: users cannot follow it
    for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
        assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_scenario_help_points_to_the_docs() -> None:
    proc = subprocess.run([sys.executable, "-m", "sitl.scenario", "--help"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 0
    assert "docs/scenarios.md" in proc.stdout and "docs/outputs.md" in proc.stdout
    assert "CONTRACT.md" not in proc.stdout
