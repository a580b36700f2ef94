"""Where the default config files are: the repository's `configs/`, else the installed copy's.

Run from a checkout (or an editable install, as `make` makes), the defaults are the
repository's `configs/`. Installed with `pip install .`, the same files ship inside
this package as `drivers/configs/` (package data, see pyproject.toml), because a
process that found no file used to fall back to its built-in values without a word:
the autopilot's lack the simulator's magnetic declination and hard iron, which made
the square's heading RMS 5.9 degrees instead of 0.63.

`default_config(name)` is the first of the two that exists, or None. A caller that
then uses its built-in values says so in one line with `builtin_defaults_warning`.
Shared by the simulator and the autopilot, which may not import each other.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

REPOSITORY_CONFIGS = Path(__file__).resolve().parents[1] / "configs"
INSTALLED_CONFIGS = Path(__file__).resolve().parent / "configs"


def default_config(name: str) -> Path | None:
    """`configs/NAME` of the repository, else of the installed package, else None."""
    for folder in (REPOSITORY_CONFIGS, INSTALLED_CONFIGS):
        path = folder / name
        if path.is_file():
            return path
    return None


def builtin_defaults_warning(name: str, who: str, stream: TextIO | None = None) -> None:
    """One line: `who` runs on its built-in values because no `configs/NAME` exists."""
    print(
        f"{who}: warning: no {name} in {REPOSITORY_CONFIGS} or {INSTALLED_CONFIGS}: "
        "built-in defaults stand in for it (pass --config FILE)",
        file=stream if stream is not None else sys.stderr,
    )
