"""QuaRC stream URIs: the thesis' forms parse; anything else fails with a message that says why."""
import pytest

from backend.link.uri import StreamUri, UriError, parse_uri


@pytest.mark.parametrize("text, host, port", [
    ("tcpip://localhost:18005", "localhost", 18005),          # the thesis' host model (appendix A)
    ("tcpip://182.168.1.65:18005", "182.168.1.65", 18005),    # the Qball's stream client
    ("TCPIP://qball-a.lab:17001/", "qball-a.lab", 17001),
    ("tcpip://[::1]:18005", "::1", 18005),
])
def test_valid_uris(text, host, port):
    u = parse_uri(text)
    assert (u.host, u.port, u.nagle) == (host, port, False)


def test_nagle_option_and_round_trip():
    u = parse_uri("tcpip://localhost:18005?nagle='on'")
    assert u.nagle and parse_uri(str(u)) == u
    assert str(StreamUri("::1", 5)) == "tcpip://[::1]:5"


@pytest.mark.parametrize("text, words", [
    ("", "empty"),
    ("localhost:18005", "expected tcpip://HOST:PORT"),
    ("udp://localhost:18005", "scheme 'udp'"),
    ("tcpip://localhost", "missing ':PORT'"),
    ("tcpip://:18005", "missing host"),
    ("tcpip://localhost:abc", "not a number"),
    ("tcpip://localhost:70000", "out of range"),
    ("tcpip://localhost:0", "out of range 1..65535"),
    ("tcpip://bad_host!:18005", "not a valid host"),
    ("tcpip://::1:18005", "in brackets"),
    ("tcpip://[::g]:18005", "not an IPv6"),
    ("tcpip://localhost:18005?bogus=1", "unknown option 'bogus'"),
    ("tcpip://localhost:18005?nagle=maybe", "must be one of on, off"),
])
def test_invalid_uris_say_why(text, words):
    with pytest.raises(UriError, match=None) as e:
        parse_uri(text)
    assert words in str(e.value)


def test_port_zero_only_for_listening():
    assert parse_uri("tcpip://127.0.0.1:0", allow_port_zero=True).port == 0
