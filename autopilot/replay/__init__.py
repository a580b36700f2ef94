"""Replay: telemetry logs read back, streamed to a ground station, and reported on."""

from autopilot.replay.reader import LogError, ReadStats, TlogReader, decode, message_ids

__all__ = ["LogError", "ReadStats", "TlogReader", "decode", "message_ids"]
