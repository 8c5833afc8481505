"""Ctrl-C as the way a user stops a long run: one line and exit status 130, not a traceback.

Every long run checkpoints at the end of each step it finishes (a planned control step, a training
chunk), so stopping one loses only the step in flight. What the user needs to hear then is that,
and where the finished work waits; the KeyboardInterrupt's traceback says neither. The CLI's
commands and the experiment scripts stop alike, through :func:`exit_on_ctrl_c`.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

CTRL_C_EXIT_STATUS = 130  # 128 + SIGINT, as a shell reports a command stopped by Ctrl-C


def interrupted_line(prog: str, saved_in: str | Path | None) -> str:
    """What a stopped ``prog`` says; ``saved_in`` is where it checkpoints, None for one that saves nothing."""
    if saved_in is None:
        return f"{prog}: interrupted"
    return f"{prog}: interrupted; the finished work is in {saved_in}, and the same command resumes it"


@contextlib.contextmanager
def exit_on_ctrl_c(prog: str, saved_in: str | Path | None) -> Iterator[None]:
    """Turns a KeyboardInterrupt out of the block into :func:`interrupted_line` on stderr and SystemExit(130)."""
    try:
        yield
    except KeyboardInterrupt:
        print(interrupted_line(prog, saved_in), file=sys.stderr)
        raise SystemExit(CTRL_C_EXIT_STATUS) from None
