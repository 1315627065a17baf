"""A damage-index page read through the window-view cache equals one read afresh.

The cache (PostgreSQL) keys a window's view by its row's version, so a window rewritten by any
writer, whichever column, must be read again; the others come from the cache. A window
rewritten between the page's two reads makes the page fall back to one statement.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import insert, update
from sqlalchemy.orm import Session

from app.db.engine import build_engine, session_factory, unit_of_work
from app.db.models import DamageWindow
from app.db.repositories.windows import WindowRange, windows_between
from app.services import views
from app.services.window_cache import WindowViewCache
from tests.factories import make_bridge

T0 = datetime(2026, 5, 1, tzinfo=UTC)
DAY = timedelta(days=1)
N_WINDOWS = 12


def _load(session: Session) -> int:
    bridge = make_bridge(session)
    now = datetime.now(UTC)
    session.execute(
        insert(DamageWindow),
        [
            {
                "bridge_id": bridge.id,
                "window_start": T0 + day * DAY,
                "window_end": T0 + (day + 1) * DAY,
                "n_passages": 100 + day,
                "di_percent": 0.1 * day,
                "di_by_group_percent": {"girder": 0.1 * day},
                "n_bins": 10,
                "n_cells": 30,
                "updated_at": now,
                "f1_count": 10,
                "f1_sum_weight_per_hz2": 10 / 0.02**2,
                "f1_sum_weighted_per_hz": 10 * 4.0 / 0.02**2,
                "f1_sum_weighted_sq": 10 * 16.0 / 0.02**2,
                "temperature_count": 10,
                "temperature_sum_c": 10 * (5.0 + day),
            }
            for day in range(N_WINDOWS)
        ],
    )
    return bridge.id


def _fresh_views(session: Session, bridge_id: int, limit: int) -> list[views.WindowView]:
    """The page's views read in one statement, without the cache."""
    return views.window_views(windows_between(session, WindowRange(bridge_id, None, None, limit)), None)


@pytest.fixture
def factory(database_url: str):  # type: ignore[no-untyped-def]
    engine = build_engine(database_url)
    yield session_factory(engine)
    engine.dispose()


@pytest.fixture
def pg_factory(postgres_url: str):  # type: ignore[no-untyped-def]
    """PostgreSQL alone: SQLite has no row versions, so there every page is one read."""
    engine = build_engine(postgres_url)
    yield session_factory(engine)
    engine.dispose()


def _rewrite_window(factory, bridge_id: int, day: int, di_percent: float) -> None:  # type: ignore[no-untyped-def]
    # Not through the service, and leaving updated_at as it was: the row's version must change anyway.
    with unit_of_work(factory) as session:
        session.execute(
            update(DamageWindow)
            .where(DamageWindow.bridge_id == bridge_id, DamageWindow.window_start == T0 + day * DAY)
            .values(di_percent=di_percent)
        )


def test_a_rewritten_window_is_read_again_and_the_others_come_from_the_cache(factory, database_url) -> None:  # type: ignore[no-untyped-def]
    with unit_of_work(factory) as session:
        bridge_id = _load(session)
    with factory() as session:
        first = views.damage_index_page(session, bridge_id, None, None, None, 100)
        assert first.windows == _fresh_views(session, bridge_id, 100)
    _rewrite_window(factory, bridge_id, 3, di_percent=7.5)
    hits_before = views.WINDOW_VIEWS.hits
    with factory() as session:
        second = views.damage_index_page(session, bridge_id, None, None, None, 100)
        assert second.windows == _fresh_views(session, bridge_id, 100)
    assert second.windows[3]["di_percent"] == 7.5
    assert [w["di_percent"] for w in second.windows[:3]] == [w["di_percent"] for w in first.windows[:3]]
    if database_url.startswith("postgresql"):
        assert views.WINDOW_VIEWS.hits - hits_before == N_WINDOWS - 1


def test_pages_and_cursors_through_the_cache(factory) -> None:  # type: ignore[no-untyped-def]
    with unit_of_work(factory) as session:
        bridge_id = _load(session)
    with factory() as session:
        whole = _fresh_views(session, bridge_id, 100)
        pages, cursor = [], None
        for _ in range(N_WINDOWS):  # bounded: 5 windows a page
            page = views.damage_index_page(session, bridge_id, None, None, cursor, 5)
            pages += page.windows
            cursor = page.next_start
            if cursor is None:
                break
        assert pages == whole
        bounded = views.damage_index_page(session, bridge_id, T0 + 2 * DAY, T0 + 6 * DAY, None, 100)
        assert bounded.windows == whole[2:6]


def test_a_window_rewritten_between_the_two_reads_makes_the_page_one_read(pg_factory, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    factory = pg_factory
    with unit_of_work(factory) as session:
        bridge_id = _load(session)
    with factory() as session:
        views.damage_index_page(session, bridge_id, None, None, None, 100)  # every view kept
    _rewrite_window(factory, bridge_id, 3, di_percent=7.5)  # the one view to read again
    real_windows_at = views.windows_at
    reads = []

    def rewritten_again_first(session, bridge, starts):  # type: ignore[no-untyped-def]
        reads.append(list(starts))
        _rewrite_window(factory, bridge_id, 3, di_percent=9.25)  # committed by another session
        return real_windows_at(session, bridge, starts)

    monkeypatch.setattr(views, "windows_at", rewritten_again_first)
    with factory() as session:
        page = views.damage_index_page(session, bridge_id, None, None, None, 100)
        assert page.windows == _fresh_views(session, bridge_id, 100)
    assert reads == [[T0 + 3 * DAY]]
    assert page.windows[3]["di_percent"] == 9.25
    misses_before = views.WINDOW_VIEWS.misses
    with factory() as session:  # the whole read's views were kept
        assert views.damage_index_page(session, bridge_id, None, None, None, 100).windows == page.windows
    assert views.WINDOW_VIEWS.misses == misses_before


def test_a_page_mostly_rewritten_is_read_in_one_statement(pg_factory, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    factory = pg_factory
    with unit_of_work(factory) as session:
        bridge_id = _load(session)
    with factory() as session:
        views.damage_index_page(session, bridge_id, None, None, None, 100)
    for day in range(N_WINDOWS // 2 + 1):  # as an activation rewrites every window
        _rewrite_window(factory, bridge_id, day, di_percent=20.0 + day)
    monkeypatch.setattr(views, "windows_at", None)  # not called: one range read instead
    with factory() as session:
        page = views.damage_index_page(session, bridge_id, None, None, None, 100)
        assert page.windows == _fresh_views(session, bridge_id, 100)
    assert page.windows[0]["di_percent"] == 20.0


def test_the_threshold_is_part_of_a_views_key(pg_factory) -> None:  # type: ignore[no-untyped-def]
    factory = pg_factory
    with unit_of_work(factory) as session:
        bridge_id = _load(session)
    with factory() as session:
        for threshold in (None, 3.5, 4.0, None):
            query = views._PageQuery(WindowRange(bridge_id, None, None, 101), threshold)
            made = views._cached_window_views(session, query)
            assert made is not None
            assert {w["damage_score_threshold"] for w in made[0]} == {threshold}


def test_the_cache_keeps_the_most_recently_used_views() -> None:
    cache: WindowViewCache[str] = WindowViewCache(max_windows=2)
    keys = [(1, day * 86_400_000_000) for day in range(3)]
    stamp = ((100, 0), None)
    cache.put_many([(keys[0], stamp, "a"), (keys[1], stamp, "b")])
    assert cache.get_many([keys[0]], [stamp]) == ["a"]  # now the newest
    cache.put_many([(keys[2], stamp, "c")])
    assert cache.get_many(keys, [stamp] * 3) == ["a", None, "c"]
    assert cache.get_many([keys[0]], [((101, 0), None)]) == [None]  # another version
    assert cache.get_many([keys[0]], [((100, 0), 4.0)]) == [None]  # another threshold
    cache.put_many([(keys[0], ((101, 0), None), "a2")])  # replaces the window's view
    assert cache.get_many([keys[0]], [((101, 0), None)]) == ["a2"]
    assert (cache.hits, cache.misses, len(cache)) == (4, 3, 2)
    with pytest.raises(ValueError, match="at least 1"):
        WindowViewCache(max_windows=0)
