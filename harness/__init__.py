"""Runs the vehicle and the simulator together: the in-process harness and batches of runs.

The one package that may import both `autopilot` and `sitl` (DESIGN.md): the
scenario runner's in-process transport (`harness.inprocess`), one scenario run
through either harness (`harness.run`), and sweeps of many runs on Ray
(`harness.batch`). Import the modules themselves; this package's import loads
nothing, so that a `sitl` alias can name a command here without importing it.
"""
