"""The README's generated parts match the code they are generated from."""

from __future__ import annotations

from pathlib import Path

from autopilot.params import PARAMETERS, README_BEGIN, README_END, markdown_table

README = Path(__file__).resolve().parents[1] / "README.md"


def test_parameter_table_is_the_generated_one() -> None:
    text = README.read_text(encoding="utf-8")
    begin, end = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    assert text[begin:end].strip() == markdown_table().strip(), (
        "README parameter table is stale: python -m autopilot.params --update-readme README.md"
    )
    for spec in PARAMETERS:
        assert f"`{spec.name}`" in text


def test_readme_leads_with_the_two_commands() -> None:
    head = README.read_text(encoding="utf-8")[:600]
    assert "make run" in head and "make test" in head
