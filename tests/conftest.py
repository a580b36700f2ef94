"""Test-wide settings: hypothesis draws the same examples on every run (no database)."""

from hypothesis import settings

settings.register_profile("jetpilot", derandomize=True, database=None, deadline=None)
settings.load_profile("jetpilot")
