"""Operator token and the single control lease: the one gate for everything that can change the vehicle.

Reading is open.  Anything that moves the vehicle or changes its parameters
needs the operator token (`Authorization: Bearer TOKEN`) and the control
lease (`X-Control-Lease: ID`, from `POST /api/control/acquire`).  One lease
exists at a time; it lapses after `control_lease_s` without use, so a vanished
operator does not lock the vehicle forever.

The lease is a secret: the holder's name is public (GET /api/status shows it),
so acquiring under that name does not hand out the holder's lease; only a
request carrying the lease itself renews it.  Header values are compared as
bytes, so any header (non-ASCII included) is a 401/403/409, never a crash.

The holder gives control back with `POST /api/control/release`; a console's
page that closes does it with a beacon (`navigator.sendBeacon` cannot send
headers), `POST /api/control/release-beacon`, whose body carries the token and
the lease: both must match, as in the headers.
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


def _bytes(value: str) -> bytes:
    # Starlette decodes headers as latin-1, so this gives back the bytes that were sent
    try:
        return value.encode("latin-1")
    except UnicodeEncodeError:
        return value.encode("utf-8", "surrogatepass")


def _same(a: str | None, b: str) -> bool:
    return a is not None and secrets.compare_digest(_bytes(a.strip()), b.encode("utf-8"))


class ControlAuthority:
    def __init__(self, token: str, lease_s: float, clock=time.monotonic):
        self.token = token
        self.lease_s = lease_s
        self.clock = clock
        self._lease: Lease | None = None
        self._lock = threading.Lock()

    def check_token(self, authorization: str | None) -> None:
        if not authorization:
            raise HTTPException(401, "operator token required: enter the token `qball serve` printed "
                                     "(a program sends it as 'Authorization: Bearer TOKEN')")
        scheme, _, value = authorization.strip().partition(" ")
        if scheme.lower() != "bearer" or not _same(value, self.token):
            raise HTTPException(403, "operator token not valid")

    def holder(self) -> dict | None:
        with self._lock:
            lease = self._current()
            return {"operator": lease.operator, "expires_in_s": round(lease.expires - self.clock(), 1)} if lease else None

    def holder_of(self, lease_id: str | None) -> str | None:
        """The operator of this lease when it is the one in force, else None."""
        with self._lock:
            lease = self._current()
            return lease.operator if lease is not None and _same(lease_id, lease.id) else None

    def token_ok(self, token: str | None) -> bool:
        return _same(token, self.token)

    def _current(self) -> Lease | None:
        if self._lease and self._lease.expires < self.clock():
            self._lease = None
        return self._lease

    def acquire(self, operator: str, lease_id: str | None = None) -> Lease:
        """A new lease when nobody holds control; the same one renewed for a request that carries it."""
        with self._lock:
            lease = self._current()
            if lease is not None:
                if not _same(lease_id, lease.id):
                    raise HTTPException(409, f"control is held by operator '{lease.operator}'; "
                                             f"it lapses in {lease.expires - self.clock():.0f} s unless used")
                lease.operator = operator
                lease.expires = self.clock() + self.lease_s
                return lease
            self._lease = Lease(secrets.token_urlsafe(24), operator, self.clock() + self.lease_s)
            return self._lease

    def release(self, lease_id: str | None) -> bool:
        with self._lock:
            if self._lease and _same(lease_id, self._lease.id):
                self._lease = None
                return True
            return False

    def check_lease(self, lease_id: str | None) -> Lease:
        with self._lock:
            lease = self._current()
            if lease is None:
                raise HTTPException(409, "no operator holds control: POST /api/control/acquire first")
            if not _same(lease_id, lease.id):
                raise HTTPException(409, f"control is held by operator '{lease.operator}': "
                                         "send its 'X-Control-Lease' or wait for it to lapse")
            lease.expires = self.clock() + self.lease_s
            return lease


AUTH_RESPONSES = {401: {"description": "no operator token"}, 403: {"description": "operator token not valid"}}
CONTROL_RESPONSES = {**AUTH_RESPONSES, 409: {"description": "another operator holds control, or none does"}}


async def require_token(request: Request, authorization: str | None = Header(None)) -> None:
    """Dependency: the operator token (async: on the event loop, no thread needed; see backend/heavy.py)."""
    request.app.state.qball.authority.check_token(authorization)


async def require_control(request: Request, authorization: str | None = Header(None),
                    x_control_lease: str | None = Header(None)) -> Lease:
    """Dependency: the operator token and the control lease."""
    auth: ControlAuthority = request.app.state.qball.authority
    auth.check_token(authorization)
    return auth.check_lease(x_control_lease)
