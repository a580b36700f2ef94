"""The root of the project's own errors: a user's mistake or a refusal, in one line.

Every error a user may cause (a bad flag, config, URL, log file) derives from
`JetpilotError`; a command catches it at its edge, prints the line and exits 2.
Anything else that escapes is a bug and keeps its traceback.
"""

from __future__ import annotations


class JetpilotError(Exception):
    """A one-line reason for a user: what was wrong, and where."""
