"""``[HOST:]PORT`` of a viewer's server (``--foxglove``), checked without any network look-up."""

from __future__ import annotations

import ipaddress

__all__ = ["DEFAULT_HOST", "parse_endpoint"]

DEFAULT_HOST = "127.0.0.1"
"""Where ``--foxglove PORT`` listens: loopback (a viewer elsewhere needs an explicit host)."""


def parse_endpoint(text: str, default_host: str = DEFAULT_HOST) -> tuple[str, int]:
    """``(host, port)`` of ``"[HOST:]PORT"``: HOST an IPv4 or IPv6 address (``[::1]:8765``) or
    ``localhost`` (names are refused: no look-up), PORT in [0, 65535] (0: any free port, the one
    bound is printed). ``ValueError`` names what was expected and what came."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"expected [HOST:]PORT (e.g. 8765 or 127.0.0.1:8765), got {text!r}")
    s = text.strip()
    host, port_text = default_host, s
    if s.startswith("["):  # [v6]:port
        end = s.find("]")
        if end < 0 or not s[end + 1:].startswith(":"):
            raise ValueError(f"expected [IPv6]:PORT, got {text!r}")
        host, port_text = s[1:end], s[end + 2:]
    elif s.count(":") == 1:
        host, port_text = s.split(":")
    elif s.count(":") > 1:
        raise ValueError(f"expected [HOST:]PORT with an IPv6 host in brackets ([::1]:8765), got {text!r}")
    if not port_text.isdigit() or int(port_text) > 65535:
        raise ValueError(f"expected a port in [0, 65535] after the host, got {port_text!r} in {text!r}")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise ValueError(f"expected an IP address or 'localhost' as the host (names are not looked up), "
                             f"got {host!r} in {text!r}") from None
    return host, int(port_text)
