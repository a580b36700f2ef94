"""The jetpilot autopilot: estimation, control, guidance, modes and the ground-station link."""
