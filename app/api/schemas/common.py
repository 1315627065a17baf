"""Pieces shared by the resource schemas: constrained types, pagination, error conversion."""

from __future__ import annotations

import base64
import binascii
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from typing import Annotated, Any, Generic, Self, TypeVar

from pydantic import (
    AfterValidator,
    AwareDatetime,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
)
from pydantic_core import PydanticCustomError

from app.errors import MAX_REPORTED_ERRORS, InvalidInput, field_error

#: Sensor codes and group names: short, ASCII, safe in URLs, logs and CSV headers.
CODE_PATTERN = r"^[A-Za-z0-9_.-]{1,64}$"
Code = Annotated[str, StringConstraints(pattern=CODE_PATTERN)]

#: Free-text names (bridges, baselines): any printable text; no control characters, which
#: PostgreSQL cannot store (NUL) and which have no place in a name shown to operators.
NAME_PATTERN = r"^[^\x00-\x1f\x7f]+$"

#: Location parts (e.g. an unknown key the client sent) are cut to this many characters.
MAX_LOC_PART_CHARS = 64

#: Largest id any table can hold (BIGINT); larger values must not reach the driver.
MAX_ID = 2**63 - 1
#: Largest id of the 32-bit tables (bridges, baselines, keys, rules, endpoints).
MAX_ID_32 = 2**31 - 1
#: Earliest time the service accepts or filters on: older is a clock error (or year 1).
EARLIEST_UTC = datetime(2000, 1, 1, tzinfo=UTC)

T = TypeVar("T")


def _to_utc(value: datetime) -> datetime:
    try:
        utc = value.astimezone(UTC)
    except OverflowError:
        raise PydanticCustomError("datetime_range", "Input is outside the representable time range") from None
    if utc < EARLIEST_UTC:
        raise PydanticCustomError("datetime_range", "Input should be in the year 2000 or later")
    return utc


#: An aware time converted to UTC; refused when naive, before 2000 or beyond year 9999 in UTC.
UtcDatetime = Annotated[AwareDatetime, AfterValidator(_to_utc)]


class RequestModel(BaseModel):
    """Base of every request body: unknown fields refused, no NaN/Infinity, no coercion of
    strings to numbers (strict), so that ``"22.4"`` in place of ``22.4`` is an error."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True, frozen=True)


class Page(BaseModel, Generic[T]):
    """One page of a list: ``next`` is the cursor of the following page, null on the last."""

    items: list[T]
    next: str | None = Field(description="Opaque cursor for the next page; null when this is the last.")

    @classmethod
    def of(cls, rows: Sequence[Any], limit: int, to_item: Callable[[Any], T]) -> Self:
        """A page from ``limit + 1`` rows fetched by id: the extra row only says a next page exists."""
        page = rows[:limit]
        return cls(
            items=[to_item(row) for row in page],
            next=encode_cursor(page[-1].id) if len(rows) > limit else None,
        )


def encode_cursor(last_id: int) -> str:
    """Opaque keyset cursor: the last id of a page, base64url so clients do not build it."""
    return base64.urlsafe_b64encode(f"id:{last_id}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str | None) -> int | None:
    """The id after which the next page starts; `InvalidInput` for a cursor we did not issue."""
    if cursor is None:
        return None
    try:
        text = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        prefix, _, number = text.partition(":")
        if prefix != "id" or not number.isdigit() or int(number) > MAX_ID:
            raise ValueError(cursor)
        return int(number)
    except (ValueError, UnicodeDecodeError, binascii.Error) as exc:
        raise InvalidInput(
            "The cursor is not one this service issued.",
            errors=[field_error(["query", "cursor"], "invalid cursor", "cursor_invalid")],
        ) from exc


def _clip(part: str | int) -> str | int:
    if isinstance(part, str) and len(part) > MAX_LOC_PART_CHARS:
        return part[:MAX_LOC_PART_CHARS] + "..."
    return part


def sanitized_errors(exc: ValidationError, prefix: tuple[str | int, ...] = ("body",)) -> list[dict[str, Any]]:
    """Pydantic errors as problem ``errors`` entries without the input (never echoed back)."""
    errors = exc.errors(include_url=False, include_input=False, include_context=False)
    return [
        field_error([*prefix, *(_clip(part) for part in err["loc"])], err["msg"], err["type"])
        for err in errors[:MAX_REPORTED_ERRORS]
    ]


def invalid_input(exc: ValidationError, prefix: tuple[str | int, ...] = ("body",)) -> InvalidInput:
    """An `InvalidInput` problem for a pydantic `ValidationError` (counts all, lists the first 50)."""
    total = exc.error_count()
    shown = sanitized_errors(exc, prefix)
    more = "" if total <= len(shown) else f" (the first {len(shown)} are listed)"
    return InvalidInput(
        f"{total} field(s) failed validation{more}; see 'errors'.",
        errors=shown,
        error_count=total,
    )


def inline_json_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The model's JSON schema with its ``$defs`` inlined, for a hand-written OpenAPI body.

    Routes that read their body themselves (strict JSON, see json_body.py) describe it with
    ``openapi_extra``; a ``#/$defs/...`` reference would not resolve inside the OpenAPI document.
    """
    schema = model.model_json_schema()
    defs = schema.pop("$defs", {})

    def resolve(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return resolve(defs[ref.removeprefix("#/$defs/")])
            return {key: resolve(value) for key, value in node.items()}
        if isinstance(node, list):
            return [resolve(item) for item in node]
        return node

    return resolve(schema)


def json_request_body(schema: dict[str, Any]) -> dict[str, Any]:
    """``openapi_extra`` declaring a required JSON request body with `schema`."""
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


M = TypeVar("M", bound=BaseModel)


def validate_object(model: type[M], obj: Any, what: str) -> M:
    """``obj`` (parsed JSON) as ``model``; `InvalidInput` naming the fields, never echoing them."""
    if not isinstance(obj, dict):
        raise InvalidInput(
            f"{what} must be a JSON object.",
            errors=[field_error(["body"], "expected an object", "object_type")],
        )
    try:
        return model.model_validate(obj)
    except ValidationError as exc:
        raise invalid_input(exc) from None


def check_period(start: datetime | None, end: datetime | None) -> None:
    """`InvalidInput` unless ``start < end`` (when both are given as query parameters)."""
    if start is not None and end is not None and not start < end:
        raise InvalidInput(
            "start must be before end.",
            errors=[field_error(["query", "end"], "end must be after start", "period_order")],
        )
