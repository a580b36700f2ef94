"""The user's side of the live tune: a yes/no question on the terminal that Ctrl-C can cut short.

The answer is read on a daemon thread (a blocking `readline` in the event loop
would stop the heartbeats the vehicle's failsafe waits for), and the question
ends at the first of the answer and the abort. End of input (a script without
a terminal) is a no.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import threading
from typing import Any

from autopilot.tune_live.abort import Abort

YES = ("y", "yes")


async def ask(question: str, abort: Abort) -> bool:
    """Print `question`, True when the user answers y or yes (False on anything else)."""
    print(question, end=" ", flush=True)
    loop = asyncio.get_running_loop()
    answer: asyncio.Future[str] = loop.create_future()

    def deliver(line: str) -> None:
        if not answer.done():
            answer.set_result(line)

    def read() -> None:
        try:
            line = sys.stdin.readline()
        except (OSError, ValueError):  # stdin closed or not readable
            line = ""
        with contextlib.suppress(RuntimeError):  # the loop ended first: nobody waits
            loop.call_soon_threadsafe(deliver, line)

    threading.Thread(target=read, name="tune-answer", daemon=True).start()
    aborted = asyncio.ensure_future(abort.event.wait())
    waiting: list[asyncio.Future[Any]] = [answer, aborted]
    try:
        await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
    finally:
        aborted.cancel()
    if not answer.done() or not answer.result().endswith("\n"):
        print()  # the question's line ends here when no answer ended it
    return answer.done() and answer.result().strip().lower() in YES
