"""Operator token and the single control lease.

Reading is open.  Anything that moves the vehicle or changes its parameters
needs the operator token (`Authorization: Bearer TOKEN`) and the control
lease (`X-Control-Lease: ID`, from `POST /api/control/acquire`).  One lease
exists at a time; it lapses after `control_lease_s` without use, so a vanished
operator does not lock the vehicle forever.
"""
from __future__ import annotations

import secrets
import threading
import time
from dataclasses import dataclass

from fastapi import Header, HTTPException, Request


@dataclass
class Lease:
    id: str
    operator: str
    expires: float


class ControlAuthority:
    def __init__(self, token: str, lease_s: float):
        self.token = token
        self.lease_s = lease_s
        self._lease: Lease | None = None
        self._lock = threading.Lock()

    def check_token(self, authorization: str | None) -> None:
        if not authorization:
            raise HTTPException(401, "operator token required: send 'Authorization: Bearer TOKEN'")
        scheme, _, value = authorization.partition(" ")
        if scheme.lower() != "bearer" or not secrets.compare_digest(value.strip(), self.token):
            raise HTTPException(403, "operator token not valid")

    def holder(self) -> dict | None:
        with self._lock:
            lease = self._current()
            return {"operator": lease.operator, "expires_in_s": round(lease.expires - time.monotonic(), 1)} if lease else None

    def _current(self) -> Lease | None:
        if self._lease and self._lease.expires < time.monotonic():
            self._lease = None
        return self._lease

    def acquire(self, operator: str) -> Lease:
        with self._lock:
            lease = self._current()
            if lease and lease.operator != operator:
                raise HTTPException(409, f"control is held by operator '{lease.operator}'; "
                                         f"it lapses in {lease.expires - time.monotonic():.0f} s unless used")
            self._lease = Lease(lease.id if lease else secrets.token_urlsafe(12), operator,
                                time.monotonic() + self.lease_s)
            return self._lease

    def release(self, lease_id: str | None) -> None:
        with self._lock:
            if self._lease and lease_id and secrets.compare_digest(self._lease.id, lease_id):
                self._lease = None

    def check_lease(self, lease_id: str | None) -> Lease:
        with self._lock:
            lease = self._current()
            if lease is None:
                raise HTTPException(409, "no operator holds control: POST /api/control/acquire first")
            if not lease_id or not secrets.compare_digest(lease.id, lease_id):
                raise HTTPException(409, f"control is held by operator '{lease.operator}': "
                                         "send its 'X-Control-Lease' or wait for it to lapse")
            lease.expires = time.monotonic() + self.lease_s
            return lease


def require_token(request: Request, authorization: str | None = Header(None)) -> None:
    """Dependency: the operator token."""
    request.app.state.qball.authority.check_token(authorization)


def require_control(request: Request, authorization: str | None = Header(None),
                    x_control_lease: str | None = Header(None)) -> Lease:
    """Dependency: the operator token and the control lease."""
    auth: ControlAuthority = request.app.state.qball.authority
    auth.check_token(authorization)
    return auth.check_lease(x_control_lease)
