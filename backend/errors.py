"""Errors a user can fix, shared by the commands and the services below them (printed as one line)."""
from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input (a bad file, a bad value); `qball` prints it as a single line."""


class LoopUnavailable(RuntimeError):
    """The vehicle loops' process (backend/loopproc.py) is not running: starting, or being restarted after it
    died. The API answers 503 in words; Land and Abort never raise it."""


def first_of(e: Exception) -> str:
    """An error of several lines (one per problem) as its first line and how many more: one line for the user."""
    lines = str(e).splitlines() or [type(e).__name__]
    return lines[0] + (f" (and {len(lines) - 1} more)" if len(lines) > 1 else "")
