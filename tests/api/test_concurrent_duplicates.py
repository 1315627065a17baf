"""Two copies of one passage racing: the database's unique key decides, nothing is doubled."""

from __future__ import annotations

import threading
import time
from datetime import UTC, datetime

import pytest

from app.api.schemas.bridges import BridgeCreate
from app.api.schemas.passages import PassageIn
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.errors import Conflict
from app.services import bridges as bridge_service
from app.services import ingestion
from tests.api.helpers import MEASURED_AT, count_rows
from tests.synthetic import bridge_body, passage_body


@pytest.mark.parametrize("same_body", [True, False])
def test_a_copy_racing_an_uncommitted_first_copy_waits_and_then_replays_or_conflicts(
    database_url: str, same_body: bool
) -> None:
    engine = build_engine(database_url)
    factory = session_factory(engine)
    settings = Settings(database_url=database_url)
    with unit_of_work(factory) as session:
        bridge_id = bridge_service.create_bridge(
            session, BridgeCreate.model_validate(bridge_body()), settings
        )[0].id
        codes = ingestion.registered_codes(session, bridge_id)
    now = datetime.now(UTC)
    limit = settings.max_samples_per_trace
    first = ingestion.prepare_passage(
        PassageIn.model_validate(passage_body("race", MEASURED_AT, 20.0)), codes, limit, now
    )
    second = (
        first
        if same_body
        else ingestion.prepare_passage(
            PassageIn.model_validate(passage_body("race", MEASURED_AT, 21.0)), codes, limit, now
        )
    )

    session_a = factory()
    # A transaction already begun (a read first, as in a batch): on PostgreSQL a unit holding
    # nothing but the insert runs it alone in autocommit, committed as soon as it returns.
    ingestion.registered_codes(session_a, bridge_id)
    outcome_a = ingestion.store_passage(session_a, bridge_id, first, now)  # inserted, not committed
    result: dict[str, object] = {}

    def copy_b() -> None:
        try:
            with unit_of_work(factory) as session_b:
                result["outcome"] = ingestion.store_passage(session_b, bridge_id, second, now)
        except Exception as exc:
            result["error"] = exc

    thread = threading.Thread(target=copy_b)
    thread.start()
    time.sleep(0.5)
    assert thread.is_alive(), "the second copy must wait for the first copy's transaction"
    session_a.commit()
    session_a.close()
    thread.join(timeout=30)
    engine.dispose()

    assert outcome_a.created
    if same_body:
        outcome_b = result["outcome"]
        assert isinstance(outcome_b, ingestion.IngestOutcome)
        assert not outcome_b.created and outcome_b.passage.id == outcome_a.passage.id
    else:
        error = result["error"]
        assert isinstance(error, Conflict)
        assert error.existing is not None and error.existing.id == outcome_a.passage.id
    assert count_rows(database_url) == (1, 1)
