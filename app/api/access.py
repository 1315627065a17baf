"""Who may call what: every route's requirement in one table, enforced by one dependency.

`REQUIREMENTS` maps each route (method and path template) to an `Access` level; the app
refuses to start when a route has no entry (`check_every_route_declared`), and a test walks
every operation of the OpenAPI schema with each role and with no key. The dependency
`authorize` runs before every route:

1. a public route (probes, documentation) passes;
2. otherwise the caller is the key in ``Authorization: Bearer ...`` (never a query string):
   no key or a bad one is 401, a role the route does not admit 403 (BFLA);
3. a bridge outside the key's scope is 404, exactly as a bridge that does not exist, so a
   key learns nothing of other bridges (BOLA); routes addressed by passage id check the
   passage's bridge themselves (`require_bridge_in_scope`);
4. each key spends a token of its rate limit (429 with ``Retry-After``).

Without any usable key in the database the service runs open (every caller is an admin);
``shm serve`` refuses that on a non-loopback address unless told ``--open``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from datetime import datetime
from enum import StrEnum
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Request
from fastapi.routing import APIRoute
from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.clock import utc_now
from app.db.engine import unit_of_work
from app.db.repositories import keys as key_repo
from app.errors import Forbidden, NotFound, Unauthenticated
from app.services import keys
from app.services.keys import OPEN_ACCESS, KeyCache, Principal, RateLimit, RateLimiter, Role


class Access(StrEnum):
    PUBLIC = "public"
    """Anyone, with or without a key: probes and documentation."""
    ADMIN = "admin"
    """Admin keys: bridges, keys, webhooks, rules."""
    READ = "read"
    """Admin and operator keys, within their bridges: trends, patterns, baselines, alerts."""
    BASELINES = "baselines"
    """Admin keys, and operator keys granted baselines: build and activate."""
    ACKNOWLEDGE = "acknowledge"
    """Admin and operator keys: acknowledge an alert."""
    INGEST = "ingest"
    """Admin and vendor keys, within their bridges: push passages."""
    PASSAGES = "passages"
    """Admin, operator and vendor keys, within their bridges: read passages."""


ROLES_ADMITTED: dict[Access, frozenset[Role]] = {
    Access.ADMIN: frozenset({Role.ADMIN}),
    Access.READ: frozenset({Role.ADMIN, Role.OPERATOR}),
    Access.BASELINES: frozenset({Role.ADMIN, Role.OPERATOR}),
    Access.ACKNOWLEDGE: frozenset({Role.ADMIN, Role.OPERATOR}),
    Access.INGEST: frozenset({Role.ADMIN, Role.VENDOR}),
    Access.PASSAGES: frozenset({Role.ADMIN, Role.OPERATOR, Role.VENDOR}),
}

#: The dashboard's session cookie: the API key itself, accepted for GET and HEAD only.
SESSION_COOKIE = "shm_session"

#: Every route's requirement. A route missing here stops the app from starting.
REQUIREMENTS: dict[tuple[str, str], Access] = {
    ("GET", "/healthz"): Access.PUBLIC,
    ("GET", "/readyz"): Access.PUBLIC,
    ("GET", "/openapi.json"): Access.PUBLIC,
    ("GET", "/docs"): Access.PUBLIC,
    ("GET", "/docs/oauth2-redirect"): Access.PUBLIC,
    ("GET", "/redoc"): Access.PUBLIC,
    ("GET", "/static/docs/redoc.standalone.js"): Access.PUBLIC,
    # Signing in to the dashboard with a key (app/web/login.py), and out.
    ("GET", "/login"): Access.PUBLIC,
    ("POST", "/login"): Access.PUBLIC,
    ("POST", "/logout"): Access.PUBLIC,
    # The dashboard (app/web). ADMIN until the pages honour a key's bridge scope; a browser
    # presents its key through /login's session cookie. A service without keys is open, so
    # the demo and `shm serve` on loopback show it to everyone.
    ("GET", "/"): Access.ADMIN,
    ("GET", "/bridges/{bridge_id}"): Access.ADMIN,
    ("GET", "/bridges/{bridge_id}/baselines/{baseline_id}"): Access.ADMIN,
    ("GET", "/passages/{passage_id}"): Access.ADMIN,
    ("POST", "/v1/bridges"): Access.ADMIN,
    ("GET", "/v1/bridges"): Access.READ,
    ("GET", "/v1/bridges/{bridge_id}"): Access.READ,
    ("PATCH", "/v1/bridges/{bridge_id}"): Access.ADMIN,
    ("POST", "/v1/bridges/{bridge_id}/passages"): Access.INGEST,
    ("POST", "/v1/bridges/{bridge_id}/passages/batch"): Access.INGEST,
    ("GET", "/v1/bridges/{bridge_id}/passages"): Access.PASSAGES,
    ("GET", "/v1/passages/{passage_id}"): Access.PASSAGES,
    ("POST", "/v1/bridges/{bridge_id}/baselines"): Access.BASELINES,
    ("GET", "/v1/bridges/{bridge_id}/baselines"): Access.READ,
    ("GET", "/v1/bridges/{bridge_id}/baselines/{baseline_id}"): Access.READ,
    ("POST", "/v1/bridges/{bridge_id}/baselines/{baseline_id}/activate"): Access.BASELINES,
    ("GET", "/v1/bridges/{bridge_id}/damage-index"): Access.READ,
    ("GET", "/v1/bridges/{bridge_id}/daf-pattern"): Access.READ,
    ("GET", "/v1/bridges/{bridge_id}/passages.csv"): Access.PASSAGES,
    ("GET", "/v1/bridges/{bridge_id}/alert-rules"): Access.READ,
    ("GET", "/v1/bridges/{bridge_id}/alert-rules/{rule_id}"): Access.READ,
    ("POST", "/v1/bridges/{bridge_id}/alert-rules"): Access.ADMIN,
    ("PATCH", "/v1/bridges/{bridge_id}/alert-rules/{rule_id}"): Access.ADMIN,
    ("DELETE", "/v1/bridges/{bridge_id}/alert-rules/{rule_id}"): Access.ADMIN,
    ("GET", "/v1/bridges/{bridge_id}/alerts"): Access.READ,
    ("POST", "/v1/bridges/{bridge_id}/alerts/{event_id}/acknowledge"): Access.ACKNOWLEDGE,
    ("GET", "/v1/bridges/{bridge_id}/webhook-endpoints"): Access.ADMIN,
    ("POST", "/v1/bridges/{bridge_id}/webhook-endpoints"): Access.ADMIN,
    ("GET", "/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint_id}"): Access.ADMIN,
    ("PATCH", "/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint_id}"): Access.ADMIN,
    ("DELETE", "/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint_id}"): Access.ADMIN,
    ("POST", "/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint_id}/rotate-secret"): Access.ADMIN,
    ("POST", "/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint_id}/test"): Access.ADMIN,
    ("GET", "/v1/bridges/{bridge_id}/webhook-endpoints/{endpoint_id}/attempts"): Access.ADMIN,
    ("GET", "/metrics"): Access.ADMIN,
    ("POST", "/v1/keys"): Access.ADMIN,
    ("GET", "/v1/keys"): Access.ADMIN,
    ("POST", "/v1/keys/{key_id}/revoke"): Access.ADMIN,
    ("GET", "/v1/audit-events"): Access.ADMIN,
}

#: Defaults sized so that a vendor's normal traffic is never limited: 300 trucks a day is
#: 0.004 passages/s, and a vendor replaying a day's backlog in single posts at 150/s fits.
DEFAULT_RATE_LIMITS = {
    Role.ADMIN: RateLimit(rate_per_s=50.0, burst=200.0),
    Role.OPERATOR: RateLimit(rate_per_s=20.0, burst=100.0),
    Role.VENDOR: RateLimit(rate_per_s=200.0, burst=1000.0),
}
#: How often a key's last-used time is written (a write per request would double the load).
LAST_USED_RESOLUTION_S = 60.0

logger = logging.getLogger(__name__)

WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


BEARER_SCHEME = "bearerAuth"
_RETRY_AFTER_HEADER = {
    "Retry-After": {"description": "Seconds until the key may send again.", "schema": {"type": "integer"}}
}
ACCESS_RESPONSES: dict[str, dict[str, Any]] = {
    "401": {"description": "No key, or one that is unknown, revoked or expired (once keys exist)"},
    "403": {"description": "The key's role may not use this route"},
    "429": {
        "description": "The key's rate limit is reached; retry after Retry-After",
        "headers": _RETRY_AFTER_HEADER,
    },
}


def add_access_openapi(document: dict[str, Any]) -> dict[str, Any]:
    """Declare the bearer key and its answers (401, 403, 429) on every non-public operation.

    Once a key exists every route but the PUBLIC ones needs ``Authorization: Bearer <key>``;
    a service without keys is open and never answers 401 (the document describes the keyed
    service). Run before `app.api.openapi.add_problem_responses`, which gives these answers
    the problem media type.
    """
    components = document.setdefault("components", {})
    components.setdefault("securitySchemes", {})[BEARER_SCHEME] = {
        "type": "http",
        "scheme": "bearer",
        "description": "An API key (shm keys create), sent as Authorization: Bearer <key>.",
    }
    for path, path_item in document.get("paths", {}).items():
        for method, operation in path_item.items():
            requirement = REQUIREMENTS.get((method.upper(), path))
            if requirement is None or requirement is Access.PUBLIC:
                continue
            operation["security"] = [{BEARER_SCHEME: []}]
            responses = operation.setdefault("responses", {})
            for status, response in ACCESS_RESPONSES.items():
                responses.setdefault(status, {}).update(response)
    return document


def check_every_route_declared(app: FastAPI) -> None:
    """Raise at start-up when a route has no entry in `REQUIREMENTS` (a forgotten rule)."""
    missing = sorted(
        f"{method} {path}"
        for method, path in route_operations(app)
        if (method, path) not in REQUIREMENTS and method != "HEAD"
    )
    if missing:
        raise RuntimeError(f"routes without an access rule in app/api/access.py: {missing}")


def route_operations(app: FastAPI) -> list[tuple[str, str]]:
    schema = app.openapi()
    operations = [(m.upper(), p) for p, ops in schema["paths"].items() for m in ops]
    # The documentation routes are not in the schema.
    operations += [("GET", p) for p in (app.openapi_url, app.docs_url, app.redoc_url) if p]
    if app.docs_url and app.swagger_ui_oauth2_redirect_url:
        operations.append(("GET", app.swagger_ui_oauth2_redirect_url))
    return operations


class AccessControl:
    """The per-process state of authentication: caches, rate limits, audit buffer."""

    def __init__(
        self,
        factory: sessionmaker[Session],
        *,
        key_cache_ttl_s: float = 10.0,
        rate_limits: dict[Role, RateLimit] | None = None,
        force_keys: bool = False,
    ) -> None:
        self.factory = factory
        self.cache = KeyCache(ttl_s=key_cache_ttl_s)
        self.limiter = RateLimiter(rate_limits or DEFAULT_RATE_LIMITS)
        self.force_keys = force_keys
        self.audit = AuditLog(factory)
        # "Is any key configured?", remembered as long as a checked key (the first key
        # closes an open service within the same time a revocation takes).
        self._keys_exist: tuple[bool, float] = (False, -float("inf"))
        self._last_used: dict[int, float] = {}
        self._lock = threading.Lock()

    def keys_required(self) -> bool:
        if self.force_keys:
            return True
        exists, checked = self._keys_exist
        if time.monotonic() - checked > self.cache.ttl_s:
            with unit_of_work(self.factory, read_only=True) as session:
                exists = keys.any_usable_key(session, utc_now())
            self._keys_exist = (exists, time.monotonic())
        return exists

    def principal_for(self, token: str) -> Principal:
        digest = keys.key_digest(token)
        principal = self.cache.get(digest)
        if principal is None:
            with unit_of_work(self.factory, read_only=True) as session:
                principal = keys.authenticate(session, token, utc_now())
            self.cache.put(digest, principal)
        self._touch(principal)
        return principal

    def _touch(self, principal: Principal) -> None:
        if principal.key_id is None:
            return
        now = time.monotonic()
        with self._lock:
            due = (
                now - self._last_used.get(principal.key_id, -LAST_USED_RESOLUTION_S) >= LAST_USED_RESOLUTION_S
            )
            if due:
                self._last_used[principal.key_id] = now
        if due:
            with unit_of_work(self.factory) as session:
                key_repo.touch_last_used(session, principal.key_id, utc_now())

    def known(self, authorization: str | None) -> Principal | None:
        """The caller if memory alone can say (no I/O): the common case, on the event loop."""
        exists, checked = self._keys_exist
        if not self.force_keys and not exists and time.monotonic() - checked <= self.cache.ttl_s:
            return OPEN_ACCESS
        if not authorization or authorization[:7].lower() != "bearer ":
            return None
        return self.cache.get(keys.key_digest(authorization[7:].strip()))

    def resolve(self, authorization: str | None) -> Principal:
        """The caller of a request (blocking: may read the database)."""
        if not self.keys_required():
            return OPEN_ACCESS
        return self.principal_for(bearer_token(authorization))


def bearer_token(authorization: str | None) -> str:
    if not authorization:
        raise Unauthenticated("This route needs an API key: send 'Authorization: Bearer <key>'.")
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise Unauthenticated("Send the API key as 'Authorization: Bearer <key>'.")
    return token.strip()


def access_control(request: Request) -> AccessControl:
    control: AccessControl = request.app.state.access
    return control


def require_bridge_in_scope(principal: Principal, bridge_id: int) -> None:
    """`NotFound` for a bridge outside the key's scope: the same answer as for no bridge."""
    if not principal.sees_bridge(bridge_id):
        raise NotFound(f"No bridge with id {bridge_id}.")


async def authorize(request: Request) -> None:
    """The dependency every route runs first (installed on the app)."""
    route = request.scope.get("route")
    method = "GET" if request.method == "HEAD" else request.method
    requirement = REQUIREMENTS.get((method, route.path)) if isinstance(route, APIRoute) else Access.PUBLIC
    if requirement is None:  # pragma: no cover - check_every_route_declared prevents it
        raise Forbidden("This route has no access rule.")
    if requirement is Access.PUBLIC:
        return
    control = access_control(request)
    header = request.headers.get("authorization")
    if header is None and method == "GET" and SESSION_COOKIE in request.cookies:
        # The dashboard's session (app/web/login.py): reads only, so never a cross-site write.
        header = f"Bearer {request.cookies[SESSION_COOKIE]}"
    principal = control.known(header)
    if principal is None:
        principal = await run_in_threadpool(control.resolve, header)
    if principal.key_id is not None:
        control.limiter.take(principal)
    request.state.principal = principal
    if principal.role not in ROLES_ADMITTED[requirement]:
        raise Forbidden(f"A {principal.role} key may not use this route.")
    if requirement is Access.BASELINES and not principal.can_manage_baselines:
        raise Forbidden("This key may read baselines but not build or activate them.")
    bridge_id = request.path_params.get("bridge_id")
    if bridge_id is not None and str(bridge_id).isdigit():
        require_bridge_in_scope(principal, int(bridge_id))


def current_principal(request: Request) -> Principal:
    principal: Principal = getattr(request.state, "principal", OPEN_ACCESS)
    return principal


PrincipalDep = Annotated[Principal, Depends(current_principal)]


class AuditLog:
    """Write actions, buffered and stored by a background thread about once a second.

    Stored apart from the action's own transaction so that auditing never slows or fails a
    write; an event is lost only if the process dies within the second after it.
    """

    def __init__(self, factory: sessionmaker[Session], flush_interval_s: float = 1.0) -> None:
        self.factory = factory
        self.flush_interval_s = flush_interval_s
        self._queue: queue.SimpleQueue[tuple[int | None, str | None, str, str, int, datetime]] = (
            queue.SimpleQueue()
        )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def record(self, principal: Principal, action: str, target: str, status: int) -> None:
        self._queue.put((principal.key_id, principal.key_prefix, action, target, status, utc_now()))

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="shm-audit", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        try:
            self.flush()
        except Exception as exc:  # never fail a shutdown over the audit trail; say what was lost
            logger.warning("audit events not stored at shutdown", extra={"error": type(exc).__name__})

    def _run(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            try:
                self.flush()
            except Exception:  # the database may be away; the events wait in the queue
                logger.warning("audit flush failed; retrying", exc_info=False)

    def flush(self) -> int:
        events = []
        while True:
            try:
                events.append(self._queue.get_nowait())
            except queue.Empty:
                break
        if not events:
            return 0
        try:
            with unit_of_work(self.factory) as session:
                key_repo.add_audit_events(session, events)
        except Exception:
            for event in events:
                self._queue.put(event)
            raise
        return len(events)


class AuditMiddleware:
    """Records each write request's caller, method, path and answer in the audit log."""

    def __init__(self, app: ASGIApp, audit: AuditLog) -> None:
        self.app = app
        self.audit = audit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in WRITE_METHODS:
            await self.app(scope, receive, send)
            return
        status = 0

        async def send_and_note(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_and_note)
        finally:
            principal = scope.get("state", {}).get("principal")
            if isinstance(principal, Principal):
                self.audit.record(principal, scope["method"], scope["path"], status)
