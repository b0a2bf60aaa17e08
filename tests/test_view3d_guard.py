"""The 3D view's port (viser) checks Host and Origin as the console does (backend/guard.py): a DNS-rebound name
is refused, and so is a WebSocket from a page of another origin; the station's own names and the view's own
page get through."""
import http.client
import socket

import pytest
import viser

from server_fixtures import make_state

from test_view3d_layers import _free_port


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    from backend.view3d import View3D
    state = make_state(tmp_path_factory.mktemp("guard"), start=False)
    v = View3D(state, port=_free_port())
    v.start()
    yield v
    v.stop()


def _get(port, host):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        c.request("GET", "/", headers={"Host": host})
        r = c.getresponse()
        return r.status, r.read()
    finally:
        c.close()


def _handshake(port, host, origin):
    """The status line of a WebSocket opening handshake with this Host and Origin."""
    req = (f"GET / HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
           "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
           f"Sec-WebSocket-Protocol: viser-v{viser.__version__}\r\n" + (f"Origin: {origin}\r\n" if origin else "") + "\r\n")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(req.encode())
        return s.recv(4096).split(b"\r\n", 1)[0].decode()


def test_a_dns_rebound_host_is_refused_and_the_stations_names_are_served(view):
    status, body = _get(view.port, "attacker.example:%d" % view.port)
    assert status == 400 and b"is not this station" in body
    assert _get(view.port, f"127.0.0.1:{view.port}")[0] == 200
    assert _get(view.port, f"localhost:{view.port}")[0] == 200


def test_a_websocket_from_another_origin_is_refused_and_the_views_own_page_connects(view):
    host = f"127.0.0.1:{view.port}"
    refused = view.refused
    assert " 403 " in _handshake(view.port, host, "http://attacker.example") + " "
    assert view.refused == refused + 1
    assert " 101 " in _handshake(view.port, host, f"http://{host}") + " "
    assert " 400 " in _handshake(view.port, "rebound.example", f"http://rebound.example") + " "
