"""`python -m sitl.batch`: the command of CONTRACT.md, run by `python -m harness.batch`.

Batches run the vehicle and the simulator together, which only `harness/` may
import (DESIGN.md: `sitl` never imports `autopilot`). This alias therefore
imports nothing of either: run as a command, it hands its arguments to
`harness.batch` by module name, so importing `sitl.batch` (or all of `sitl`)
still loads no `autopilot` module.
"""

from __future__ import annotations

import runpy

TARGET = "harness.batch"

if __name__ == "__main__":
    runpy.run_module(TARGET, run_name="__main__", alter_sys=True)
