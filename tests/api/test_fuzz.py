"""Schemathesis against the app's own OpenAPI document: every check, a valid and an invalid key.

Each operation gets a bounded number of generated requests (positive and negative), sent
in-process to the ASGI app with keys required and an admin key; every built-in check runs,
``ignored_auth`` included (it re-sends a successful request without the key and with a wrong
one, which must be refused). One SQLite database for the whole module, with a bridge in it.
Checks that cannot hold for an operation are excluded for that operation only, below, each
with the reason.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.specs.openapi import checks as openapi_checks

from app.clock import utc_now
from app.config import Settings
from app.db.engine import build_engine, session_factory, unit_of_work
from app.main import create_app
from app.services import keys
from tests.synthetic import bridge_body

load_all_checks()
ALL_CHECKS = CHECKS.get_all()

_CROSS_FIELD = "rules across fields or against stored data, which JSON Schema cannot express"

#: Checks that are inherently inapplicable to an operation, with why. positive_data_acceptance
#: sends schema-valid bodies and expects a 2xx; these operations rightly refuse some with 422.
EXCLUDED: dict[str, dict[Any, str]] = {
    # A passage must name the bridge's sensor codes and meet cross-field rules (spacings =
    # weights - 1, equal trace lengths, at least one filter span, not in the future).
    "POST /v1/bridges/{bridge_id}/passages": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    "POST /v1/bridges/{bridge_id}/passages/batch": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    # Sensors must lie on the deck (x_m <= span_m, y_m <= width_m), codes be unique.
    "POST /v1/bridges": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    # The pre-filter cut-off must be above the bridge's f1 and under the stored passages' Nyquist.
    "PATCH /v1/bridges/{bridge_id}": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    # start < end, and the period must hold processed passages.
    "POST /v1/bridges/{bridge_id}/baselines": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    # endpoint_ids must name the bridge's endpoints; sensor_group goes with group_di_percent
    # only; "auto" with the damage score only; the clear threshold below the trigger.
    "POST /v1/bridges/{bridge_id}/alert-rules": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    "PATCH /v1/bridges/{bridge_id}/alert-rules/{rule_id}": {
        openapi_checks.positive_data_acceptance: _CROSS_FIELD
    },
    # The URL must be http(s) to an allowed host (the SSRF policy resolves the name).
    "POST /v1/bridges/{bridge_id}/webhook-endpoints": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
    # expires_at must be in the future; bridge_ids must exist.
    "POST /v1/keys": {openapi_checks.positive_data_acceptance: _CROSS_FIELD},
}


def _admin_key(database_url: str) -> str:
    engine = build_engine(database_url)
    try:
        with unit_of_work(session_factory(engine)) as session:
            _, token = keys.create_key(
                session,
                name="fuzz",
                role=keys.Role("admin"),
                bridge_ids=None,
                can_manage_baselines=True,
                expires_at=None,
                now=utc_now(),
            )
        return token
    finally:
        engine.dispose()


# The schema is read at import (parametrisation needs it): the app is built on a database
# path that the module fixture migrates and fills before the first request.
_DB_DIR = tempfile.TemporaryDirectory(prefix="shm-fuzz-")
DATABASE_URL = f"sqlite:///{_DB_DIR.name}/shm.sqlite3"
APP = create_app(Settings(database_url=DATABASE_URL, require_api_keys=True))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def fuzz_world(sqlite_template: Path) -> Iterator[dict]:
    shutil.copyfile(sqlite_template, Path(_DB_DIR.name) / "shm.sqlite3")
    token = _admin_key(DATABASE_URL)
    with TestClient(APP) as client:  # the lifespan runs (audit thread) for the whole module
        created = client.post("/v1/bridges", json=bridge_body(), headers={"Authorization": f"Bearer {token}"})
        assert created.status_code == 201, created.text
        yield {"token": token}
    APP.state.engine.dispose()
    _DB_DIR.cleanup()


def _has_integral_float(value: object) -> bool:
    if isinstance(value, float):
        return value.is_integer()
    if isinstance(value, dict):
        return any(_has_integral_float(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_integral_float(v) for v in value)
    return False


@schema.parametrize()
@settings(
    max_examples=10,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
)
def test_every_operation_against_its_schema(case: Any, fuzz_world: dict) -> None:
    excluded = list(EXCLUDED.get(f"{case.method.upper()} {case.path}", {}))
    query = case.query or {}
    if "cursor" in query:
        # A cursor is an opaque token the service issued (tamper-checked): a schema-valid
        # string it did not issue is rightly 422, and no schema can describe the issued ones.
        excluded.append(openapi_checks.positive_data_acceptance)
    if _has_integral_float(case.body):
        # The request models are strict: an integer field refuses 28.0, which JSON Schema's
        # "integer" admits (a deliberate choice: a vendor sending 28.0 for a count has a bug).
        excluded.append(openapi_checks.positive_data_acceptance)
    if "start" in query or "end" in query:
        # start < end is a rule across two parameters, and times are refused outside the years
        # 2000-2099 (a date-time format has no bounds in JSON Schema).
        excluded.append(openapi_checks.positive_data_acceptance)
    case.call_and_validate(
        headers={"Authorization": f"Bearer {fuzz_world['token']}"},
        checks=ALL_CHECKS,
        excluded_checks=excluded,
    )
