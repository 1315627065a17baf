"""Running the API under uvicorn with every connection bounded in time.

uvicorn's own options bound the wait between requests (``timeout_keep_alive``), the number
of connections and tasks (``limit_concurrency``, beyond which it answers 503) and the size of
an incomplete request head (``h11_max_incomplete_event_size``, h11 only). Two things it
lacks are added here:

* a header timeout: a connection must deliver a complete request head within
  ``header_timeout_s`` of opening (or of its first byte after a previous response), else it is
  closed. Without it, a connection that sends nothing, or half a request line, stays open
  until the file-descriptor limit (2,000 idle connections were accepted and none closed);
* the 400 that uvicorn sends for a request it cannot parse (a bad ``Content-Length``, a
  broken request line) is a problem document, like every other error.

The body timeout is ASGI middleware (`app.api.timeouts`).
"""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import orjson
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from app.api.problems import PROBLEM_JSON, problem_body
from app.config import Settings


class BoundedHttpToolsProtocol(HttpToolsProtocol):
    """httptools protocol with a header timeout and problem-document 400s."""

    header_timeout_s: float = 10.0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._header_timer: asyncio.TimerHandle | None = None

    def _arm_header_timer(self) -> None:
        if self._header_timer is None:
            self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timed_out)

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timed_out(self) -> None:
        self._header_timer = None
        if not self.transport.is_closing():
            self.transport.close()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._arm_header_timer()  # a new request head started: it has header_timeout_s

    def on_headers_complete(self) -> None:
        self._cancel_header_timer()
        super().on_headers_complete()

    def send_400_response(self, msg: str) -> None:
        body = orjson.dumps(
            problem_body(
                400,
                "malformed-request",
                "Malformed request",
                f"The HTTP request could not be parsed: {msg}",
            )
        )
        head = [b"HTTP/1.1 400 Bad Request\r\n"]
        for name, value in self.server_state.default_headers:
            head.extend([name, b": ", value, b"\r\n"])
        head.extend(
            [
                b"content-type: " + PROBLEM_JSON.encode() + b"\r\n",
                b"content-length: " + str(len(body)).encode("ascii") + b"\r\n",
                b"connection: close\r\n",
                b"\r\n",
            ]
        )
        self.transport.write(b"".join(head) + body)
        self.transport.close()


def protocol_class(header_timeout_s: float) -> type[BoundedHttpToolsProtocol]:
    """A protocol class with this header timeout (uvicorn takes a class, not an instance)."""
    return type(
        "BoundedHttpToolsProtocol", (BoundedHttpToolsProtocol,), {"header_timeout_s": header_timeout_s}
    )


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """The keyword arguments `shm serve` passes to ``uvicorn.run`` (all documented in README)."""
    return {
        "http": protocol_class(settings.header_timeout_s),
        "timeout_keep_alive": settings.keep_alive_timeout_s,
        "limit_concurrency": settings.max_connections,
        "h11_max_incomplete_event_size": 64 * 1024,
        "timeout_graceful_shutdown": 30,
        "log_config": None,
        "access_log": False,
    }


def reuse_port_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to (`host`, `port`) with ``SO_REUSEPORT`` (Linux), for ``shm serve
    --reuse-port``.

    Several processes that each bind such a socket share the port, and the kernel spreads new
    connections among them by a hash of each connection's addresses. With one socket shared by
    forked processes (``uvicorn --workers``) each connection goes to whichever process is
    waiting in ``accept`` first, so a client's burst of keep-alive connections can all land on
    one process while the others idle.
    """
    if not hasattr(socket, "SO_REUSEPORT"):
        raise OSError("SO_REUSEPORT is not available on this platform")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP, not 0: asyncio turns Nagle's algorithm off (TCP_NODELAY) only on sockets whose
    # protocol says TCP, and accepted sockets inherit the listener's. With 0 a response's last
    # segment could wait for the client's delayed ACK.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock
