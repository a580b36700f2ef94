"""`python docs/update.py`: rewrite the generated parts of the documentation from the code.

The parameter table (docs/parameters.md) comes from `autopilot/params.py` (the same
as `python -m autopilot.params --update-readme docs/parameters.md`), the config key
tables (docs/configs.md) from the config dataclasses; each sits between two HTML
comment markers. `tests/test_docs.py` fails when a page differs from what this writes.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from autopilot.config import AutopilotConfig  # noqa: E402
from autopilot.params import update_readme  # noqa: E402
from drivers.tomlconfig import markdown_tables  # noqa: E402
from sitl.config import BoatConfig  # noqa: E402

DOCS = Path(__file__).resolve().parent


def generated() -> dict[str, str]:
    """docs/configs.md's marker name -> the text between that marker pair."""
    return {
        "boat": markdown_tables(BoatConfig, "###"),
        "autopilot": markdown_tables(AutopilotConfig, "###"),
    }


def markers(name: str) -> tuple[str, str]:
    begin = f"<!-- generated:{name}:begin (python docs/update.py) -->"
    return begin, f"<!-- generated:{name}:end -->"


def replaced(text: str, name: str, body: str) -> str:
    begin, end = markers(name)
    start, stop = text.index(begin) + len(begin), text.index(end)
    return f"{text[:start]}\n{body}\n{text[stop:]}"


def current(text: str, name: str) -> str:
    begin, end = markers(name)
    return text[text.index(begin) + len(begin) : text.index(end)].strip()


def main() -> int:
    # The parameter table has the markers `python -m autopilot.params --update-readme` writes.
    update_readme(str(DOCS / "parameters.md"))
    path = DOCS / "configs.md"
    text = path.read_text(encoding="utf-8")
    for name, body in generated().items():
        text = replaced(text, name, body)
    path.write_text(text, encoding="utf-8")
    print("docs/update.py: parameters.md and configs.md rewritten", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
