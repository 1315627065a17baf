"""API keys: issued once, stored hashed, refused when unknown, revoked or expired; rate limits."""

from __future__ import annotations

import hashlib
from datetime import timedelta

import pytest
from sqlalchemy import select

from app.api.schemas.bridges import BridgeCreate
from app.clock import utc_now
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import ApiKey
from app.errors import InvalidInput, NotFound, TooManyRequests, Unauthenticated
from app.services import bridges, keys
from tests.synthetic import bridge_body


@pytest.fixture
def factory(database_url: str):
    engine = build_engine(database_url)
    yield session_factory(engine)
    engine.dispose()


def _bridge(factory) -> int:
    with unit_of_work(factory) as session:
        bridge, _ = bridges.create_bridge(session, BridgeCreate.model_validate(bridge_body()), Settings())
        return bridge.id


def test_a_key_is_stored_only_as_its_hash_and_authenticates(factory) -> None:
    now = utc_now()
    with unit_of_work(factory) as session:
        key, token = keys.create_key(
            session,
            name="ci",
            role=keys.Role.ADMIN,
            bridge_ids=None,
            can_manage_baselines=False,
            expires_at=None,
            now=now,
        )
    assert token.startswith(key.prefix + "_")
    secret = token.split("_", 2)[2]
    assert len(secret) >= 43  # 256 bits in base64url
    with unit_of_work(factory, read_only=True) as session:
        row = session.scalar(select(ApiKey))
        assert row is not None and row.key_sha256 == hashlib.sha256(token.encode()).hexdigest()
        assert token not in str(vars(row))
        principal = keys.authenticate(session, token, now)
    assert principal.role is keys.Role.ADMIN and principal.bridge_ids is None


@pytest.mark.parametrize(
    "mangle",
    [
        lambda t: t[:-1] + ("A" if t[-1] != "A" else "B"),
        lambda t: "shm_00000000_" + t.split("_")[2],
        lambda t: "x",
    ],
)
def test_a_wrong_key_is_refused(factory, mangle) -> None:
    now = utc_now()
    with unit_of_work(factory) as session:
        _, token = keys.create_key(
            session,
            name="ci",
            role=keys.Role.ADMIN,
            bridge_ids=None,
            can_manage_baselines=False,
            expires_at=None,
            now=now,
        )
    with unit_of_work(factory, read_only=True) as session, pytest.raises(Unauthenticated):
        keys.authenticate(session, mangle(token), now)


def test_revoked_and_expired_keys_are_refused(factory) -> None:
    now = utc_now()
    bridge_id = _bridge(factory)
    with unit_of_work(factory) as session:
        revoked, revoked_token = keys.create_key(
            session,
            name="old",
            role=keys.Role.VENDOR,
            bridge_ids=[bridge_id],
            can_manage_baselines=False,
            expires_at=None,
            now=now,
        )
        _, expiring_token = keys.create_key(
            session,
            name="tmp",
            role=keys.Role.VENDOR,
            bridge_ids=[bridge_id],
            can_manage_baselines=False,
            expires_at=now + timedelta(hours=1),
            now=now,
        )
        keys.revoke_key(session, revoked.id, now)
    with unit_of_work(factory, read_only=True) as session:
        with pytest.raises(Unauthenticated, match="revoked"):
            keys.authenticate(session, revoked_token, now)
        assert keys.authenticate(session, expiring_token, now).bridge_ids == frozenset({bridge_id})
        with pytest.raises(Unauthenticated, match="expired"):
            keys.authenticate(session, expiring_token, now + timedelta(hours=2))


def test_scoped_roles_need_existing_bridges(factory) -> None:
    now = utc_now()
    with unit_of_work(factory) as session:
        with pytest.raises(InvalidInput):
            keys.create_key(
                session,
                name="v",
                role=keys.Role.VENDOR,
                bridge_ids=[],
                can_manage_baselines=False,
                expires_at=None,
                now=now,
            )
        with pytest.raises(NotFound):
            keys.create_key(
                session,
                name="v",
                role=keys.Role.OPERATOR,
                bridge_ids=[999],
                can_manage_baselines=False,
                expires_at=None,
                now=now,
            )


def test_rate_limiter_allows_the_burst_then_answers_with_the_wait() -> None:
    limiter = keys.RateLimiter({keys.Role.VENDOR: keys.RateLimit(rate_per_s=1.0, burst=3)})
    vendor = keys.Principal(7, "shm_x", keys.Role.VENDOR, frozenset({1}), False)
    for _ in range(3):
        limiter.take(vendor)
    with pytest.raises(TooManyRequests) as refused:
        limiter.take(vendor)
    assert refused.value.retry_after_s == 1


def test_cli_creates_lists_and_revokes(tmp_path, monkeypatch, capsys, sqlite_url) -> None:
    from app.cli import main

    monkeypatch.setenv("SHM_DATABASE_URL", sqlite_url)
    from app.config import get_settings

    get_settings.cache_clear()
    try:
        assert main(["keys", "create", "--role", "admin", "--name", "first"]) == 0
        token = capsys.readouterr().out.strip().splitlines()[-1]
        assert token.startswith("shm_")
        assert main(["keys", "list"]) == 0
        assert "admin" in capsys.readouterr().out
        assert main(["keys", "revoke", "1"]) == 0
        assert main(["keys", "revoke", "99"]) == 2
    finally:
        get_settings.cache_clear()


def test_serve_refuses_a_public_address_while_no_key_exists(monkeypatch, capsys, sqlite_url) -> None:
    from app import cli
    from app.config import get_settings

    monkeypatch.setenv("SHM_DATABASE_URL", sqlite_url)
    get_settings.cache_clear()
    served: list[str] = []

    def serve(server, sockets=None) -> None:  # type: ignore[no-untyped-def]
        served.append(server.config.host)
        server.started = True

    monkeypatch.setattr("uvicorn.Server.run", serve)
    try:
        assert cli.main(["serve", "--host", "0.0.0.0", "--no-worker"]) == 2
        assert "no API key exists" in capsys.readouterr().err and served == []
        assert cli.main(["serve", "--host", "127.0.0.1", "--no-worker"]) == 0
        assert cli.main(["serve", "--host", "0.0.0.0", "--no-worker", "--open"]) == 0
        assert cli.main(["keys", "create", "--role", "admin", "--name", "ops"]) == 0
        assert cli.main(["serve", "--host", "0.0.0.0", "--no-worker"]) == 0
        assert served == ["127.0.0.1", "0.0.0.0", "0.0.0.0"]
    finally:
        get_settings.cache_clear()


def test_serve_exits_non_zero_when_the_server_cannot_start(monkeypatch, capsys, sqlite_url) -> None:
    """As ``uvicorn.run`` does: 3 when the server did not start; 2 when ``--reuse-port`` cannot
    bind (here the port is held by a socket without SO_REUSEPORT)."""
    import socket

    from app import cli
    from app.config import get_settings

    monkeypatch.setenv("SHM_DATABASE_URL", sqlite_url)
    get_settings.cache_clear()
    monkeypatch.setattr("uvicorn.Server.run", lambda server, sockets=None: None)  # never started
    try:
        assert cli.main(["serve", "--no-worker"]) == cli.STARTUP_FAILURE_EXIT_CODE == 3
        with socket.socket() as held:
            held.bind(("127.0.0.1", 0))
            held.listen()
            port = str(held.getsockname()[1])
            assert cli.main(["serve", "--no-worker", "--reuse-port", "--port", port]) == 2
        assert "with SO_REUSEPORT" in capsys.readouterr().err
    finally:
        get_settings.cache_clear()


def test_bootstrap_key_is_written_once_to_a_private_file(tmp_path, monkeypatch, capsys, sqlite_url) -> None:
    import stat

    from app import cli
    from app.config import get_settings

    monkeypatch.setenv("SHM_DATABASE_URL", sqlite_url)
    get_settings.cache_clear()
    target = tmp_path / "admin.key"
    try:
        args = ["keys", "create", "--role", "admin", "--name", "boot", "--if-none", "--output", str(target)]
        assert cli.main(args) == 0
        first = target.read_text()
        assert first.startswith("shm_") and stat.S_IMODE(target.stat().st_mode) == 0o600
        assert first.strip() not in capsys.readouterr().out  # never printed
        assert cli.main(args) == 0  # a second start of the one-shot service creates nothing
        assert target.read_text() == first
    finally:
        get_settings.cache_clear()
