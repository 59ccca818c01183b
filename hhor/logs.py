"""Where a stage's messages go when a workflow rule runs it: the rule's log file, and one line on the console."""

from __future__ import annotations

import sys
from pathlib import Path


def send_stderr_to(log: str | Path) -> None:
    """Send stderr (progress bars, warnings, tracebacks) to the file ``log``; an uncaught exception still prints
    its one-line message (``Kind: message``) on the console, so a failing job says why without opening the log."""
    sys.stderr = open(log, "w")

    def hook(kind, error, tb):
        sys.__excepthook__(kind, error, tb)  # the traceback, to the log
        print(f"{kind.__name__}: {error}", file=sys.__stderr__)

    sys.excepthook = hook
