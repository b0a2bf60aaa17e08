"""QuaRC stream URIs: `tcpip://HOST:PORT[?option=value,...]`, parsed and validated.

QuaRC names a TCP stream endpoint the way its Stream Server / Stream Client
blocks do (link.md): `tcpip://localhost:18005` for the host's server,
`tcpip://182.168.1.65:18005` for the Qball's client.  The only option this
implementation understands is QuaRC's `nagle` ('on' or 'off'; off by default,
so each message leaves at once).  Anything else is an error that says what was
expected: a wrong URI must never silently become a different address.
"""
from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass

SCHEME = "tcpip"
PORT_MAX = 65535
# A DNS name: labels of letters, digits and hyphens (RFC 1123), dot-separated.
_HOSTNAME = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
_OPTIONS = {"nagle": ("on", "off")}


class UriError(ValueError):
    """A stream URI that cannot be used; the message quotes it and says what is wrong."""


@dataclass(frozen=True)
class StreamUri:
    """A parsed `tcpip://host:port` URI (host without IPv6 brackets)."""

    host: str
    port: int
    nagle: bool = False

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{SCHEME}://{host}:{self.port}" + ("?nagle='on'" if self.nagle else "")

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port


def parse_uri(text: str, allow_port_zero: bool = False) -> StreamUri:
    """Parse a QuaRC TCP URI.

    allow_port_zero: for a listening endpoint, port 0 asks the OS for a free
    port (tests use it); a connecting endpoint needs a real port.
    """
    if not isinstance(text, str) or not text.strip():
        raise UriError("empty stream URI: expected tcpip://HOST:PORT, e.g. tcpip://localhost:18005")
    raw = text.strip()
    scheme, sep, rest = raw.partition("://")
    if not sep:
        raise UriError(f"'{raw}': expected tcpip://HOST:PORT, e.g. tcpip://localhost:18005")
    if scheme.lower() != SCHEME:
        raise UriError(f"'{raw}': scheme '{scheme}' is not supported; QuaRC TCP streams use tcpip://HOST:PORT")
    rest, _, query = rest.partition("?")
    rest = rest.rstrip("/")
    if rest.startswith("["):                       # [IPv6]:port
        end = rest.find("]")
        if end < 0:
            raise UriError(f"'{raw}': unterminated '[' in the IPv6 host")
        host, after = rest[1:end], rest[end + 1:]
        if not after.startswith(":"):
            raise UriError(f"'{raw}': missing ':PORT' after the host")
        port_text = after[1:]
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            raise UriError(f"'{raw}': '{host}' is not an IPv6 address") from None
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise UriError(f"'{raw}': missing ':PORT' (QuaRC's host uses 18005)")
        if not host:
            raise UriError(f"'{raw}': missing host")
        if ":" in host:
            raise UriError(f"'{raw}': an IPv6 host must be in brackets, e.g. tcpip://[::1]:18005")
        if not _HOSTNAME.match(host):
            raise UriError(f"'{raw}': '{host}' is not a valid host name or IPv4 address")
    if not port_text.isdigit():
        raise UriError(f"'{raw}': port '{port_text}' is not a number")
    port = int(port_text)
    lo = 0 if allow_port_zero else 1
    if not lo <= port <= PORT_MAX:
        raise UriError(f"'{raw}': port {port} is out of range {lo}..{PORT_MAX}")
    nagle = False
    if query:
        for item in query.split(","):
            key, eq, value = item.partition("=")
            key, value = key.strip(), value.strip().strip("'\"")
            if key not in _OPTIONS:
                raise UriError(f"'{raw}': unknown option '{key}' (supported: {', '.join(_OPTIONS)})")
            if not eq or value not in _OPTIONS[key]:
                raise UriError(f"'{raw}': option {key} must be one of {', '.join(_OPTIONS[key])}")
            nagle = value == "on"
    return StreamUri(host, port, nagle)
