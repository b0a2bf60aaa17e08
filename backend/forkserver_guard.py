"""Imported by the analysis forkserver as it starts (backend/workers.py `_context`): it dies with the server.

The forkserver is the server's child; with `PR_SET_PDEATHSIG` it is killed when the server's thread that
started it ends (`qball serve` starts it from its main thread: `workers.start`), so a server killed with
kill -9 leaves no forkserver behind, and its workers (the forkserver's children, with the same guard) follow.
"""
from backend.workers import die_with_parent

die_with_parent()
