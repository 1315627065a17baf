"""Request body read timeout (uvicorn has none): a client that stops sending gets a 408.

uvicorn bounds the time between requests (``timeout_keep_alive``) and, with the protocol in
`app.api.server`, the time to send the headers; nothing bounds the body. Here the whole body
must arrive within ``body_timeout_s`` of the first ``receive()``. When it does not, the
application's read fails, its answer is dropped and the client gets a 408 problem document
with ``Connection: close``.
"""

from __future__ import annotations

import asyncio

import orjson
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.problems import PROBLEM_JSON, problem_body
from app.errors import ProblemError


class BodyTimeout(ProblemError):
    status, slug, title = 408, "request-timeout", "Request timeout"


class BodyTimeoutMiddleware:
    """Bound the time to receive a request body, seconds."""

    def __init__(self, app: ASGIApp, *, body_timeout_s: float) -> None:
        self.app = app
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        state = _BodyClock(self.body_timeout_s, receive, send)
        try:
            await self.app(scope, state.receive, state.send)
        except Exception:
            if not state.timed_out:
                raise
        if state.timed_out and not state.started:
            await _send_408(send, self.body_timeout_s, scope.get("path", ""))


class _BodyClock:
    """The deadline of one request's body; after a timeout, drops the application's answer."""

    def __init__(self, timeout_s: float, receive: Receive, send: Send) -> None:
        self.timeout_s = timeout_s
        self.deadline: float | None = None
        self.timed_out = False
        self.started = False
        self.done = False
        self._receive = receive
        self._send = send

    async def receive(self) -> Message:
        if self.done:
            return await self._receive()  # after the body only a disconnect can come
        if self.deadline is None:
            self.deadline = asyncio.get_running_loop().time() + self.timeout_s
        # One timer handle per chunk; ``asyncio.wait_for`` would wrap each chunk's read in a
        # task of its own (a 400 KB passage arrives in several chunks).
        try:
            async with asyncio.timeout_at(self.deadline):
                message = await self._receive()
        except TimeoutError:
            self.timed_out = True
            raise BodyTimeout(f"The request body did not arrive within {self.timeout_s:g} s.") from None
        if message["type"] != "http.request" or not message.get("more_body", False):
            self.done = True
        return message

    async def send(self, message: Message) -> None:
        if self.timed_out and not self.started:
            return
        if message["type"] == "http.response.start":
            self.started = True
        await self._send(message)


async def _send_408(send: Send, timeout_s: float, path: str) -> None:
    body = orjson.dumps(
        problem_body(
            408,
            BodyTimeout.slug,
            BodyTimeout.title,
            f"The request body did not arrive within {timeout_s:g} s; nothing was stored.",
            path or None,
            body_timeout_s=timeout_s,
        )
    )
    await send(
        {
            "type": "http.response.start",
            "status": 408,
            "headers": [
                (b"content-type", PROBLEM_JSON.encode()),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
