"""Query results as numpy columns, without a Python object per row.

The DI of a year of windows reads ~10^5 accumulator rows; building a Python tuple per
row (and a float per value) costs more than the whole computation. On PostgreSQL the
query is wrapped as ``SELECT string_agg(int4send(c1) || float8send(c2) ..., '') FROM
(query)``: one bytea of fixed-width binary records, fetched in binary format, which
numpy reads as one structured array. Elsewhere (SQLite) rows come through the DB-API
cursor and numpy converts the list of tuples in C.
"""

from __future__ import annotations

import struct
import weakref
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
import psycopg
from psycopg.adapt import Dumper
from psycopg.pq import Format
from sqlalchemy import ColumnElement, Executable, Integer, Select, func
from sqlalchemy import cast as sql_cast
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import InstrumentedAttribute, Session
from sqlalchemy.sql import ClauseElement

# Column kinds: PostgreSQL type, its binary send function, big-endian wire dtype,
# dtype handed back.
_KINDS = {
    "int4": ("integer", "int4send", ">i4", np.int64),
    "int8": ("bigint", "int8send", ">i8", np.int64),
    "float8": ("double precision", "float8send", ">f8", np.float64),
    # timestamptz on the wire: microseconds since 2000-01-01 UTC; handed back as
    # microseconds since the Unix epoch.
    "timestamp_us": ("timestamptz", "timestamptz_send", ">i8", np.int64),
}
_PG_EPOCH_OFFSET_US = 946_684_800 * 1_000_000


def sqlite_epoch_us(column: ColumnElement[Any] | InstrumentedAttribute[Any]) -> ColumnElement[int]:
    """A UTC datetime column as integer microseconds since the Unix epoch, in SQLite (which stores
    it as 'YYYY-MM-DD HH:MM:SS.ffffff'): a portable query's ``timestamp_us`` column."""
    whole_s = func.strftime("%s", column) * 1_000_000
    return whole_s + func.coalesce(sql_cast(func.substr(column, 21, 6), Integer), 0)


def is_postgresql(session: Session) -> bool:
    return session.get_bind().dialect.name == "postgresql"


# --- numpy arrays as query parameters -------------------------------------------------


class PgArray:
    """A 1-D numpy array passed to PostgreSQL as one binary array parameter.

    psycopg adapts a Python list element by element (about 1.3 us per float in text
    format, measured); these are written by numpy in PostgreSQL's binary array format
    in one go. Use in ``CAST(:name AS <type>[])``; NaN stays NaN (no NULLs).
    """

    __slots__ = ("values",)
    element_oid: ClassVar[int]
    wire: ClassVar[str]

    def __init__(self, values: Any) -> None:
        self.values = np.ascontiguousarray(values).reshape(-1)

    def __len__(self) -> int:
        return len(self.values)


class Float8Array(PgArray):
    element_oid, wire = 701, ">f8"


class Int4Array(PgArray):
    element_oid, wire = 23, ">i4"


class Int8Array(PgArray):
    element_oid, wire = 20, ">i8"


def _array_dumper(array_class: type[PgArray], array_oid: int) -> type[Dumper]:
    wire = np.dtype(array_class.wire)

    class ArrayDumper(Dumper):
        format = Format.BINARY
        oid = array_oid

        def dump(self, obj: PgArray) -> bytes:
            n = len(obj.values)
            if not n:
                return struct.pack(">iii", 0, 0, array_class.element_oid)
            items = np.empty(n, dtype=np.dtype([("len", ">i4"), ("v", wire)]))
            items["len"] = wire.itemsize
            items["v"] = obj.values
            return struct.pack(">iiiii", 1, 0, array_class.element_oid, n, 1) + items.tobytes()

    return ArrayDumper


# Registered globally, so every psycopg connection opened after this import knows them.
for _class, _oid in ((Float8Array, 1022), (Int4Array, 1007), (Int8Array, 1016)):
    psycopg.adapters.register_dumper(_class, _array_dumper(_class, _oid))


# --- rows with large binary columns ----------------------------------------------------


_COMPILED: weakref.WeakKeyDictionary[Dialect, dict[int, tuple[ClauseElement, Any]]] = (
    weakref.WeakKeyDictionary()
)


def compiled_once(stmt: ClauseElement, dialect: Dialect) -> Any:
    """``stmt`` compiled for ``dialect``, the first time only: for statements built once.

    Per dialect object, not per dialect name: its bind processors carry the engine's own
    settings (the JSON serializer). SQLAlchemy's own cache would build a key from the whole
    statement tree on every run instead.
    """
    per_statement = _COMPILED.setdefault(dialect, {})
    entry = per_statement.get(id(stmt))
    if entry is None:  # the statement is kept with it, so its id is never reused
        entry = per_statement[id(stmt)] = (stmt, stmt.compile(dialect=dialect))
    return entry[1]


def bound_params(compiled: Any, params: Mapping[str, Any]) -> dict[str, Any]:
    """A compiled statement's parameters from ``params``, through its columns' bind processing
    (what a session would send: a `UTCDateTime` in UTC, a JSON value as text)."""
    bound = compiled.construct_params(dict(params))
    for name, process in compiled._bind_processors.items():
        if name in bound:
            bound[name] = process(bound[name])
    return dict(bound)


def fetch_tuples_binary(
    session: Session, stmt: Select[Any], params: Mapping[str, Any]
) -> list[tuple[Any, ...]]:
    """Rows of a PostgreSQL SELECT fetched in binary format, as the driver hands them over.

    No result processing: for columns whose driver values are already what the caller needs
    (numbers, text; timestamps in the session's UTC), where SQLAlchemy's per-value processing and
    the text protocol's parsing would cost more than the rest of the work. The statement is
    compiled once, so build it once (its ``bindparam`` values come in ``params``).
    """
    compiled = compiled_once(stmt, session.get_bind().dialect)
    raw = session.connection().connection.driver_connection
    with raw.cursor(binary=True) as cursor:  # type: ignore[union-attr]
        cursor.execute(compiled.string, bound_params(compiled, params))
        return cursor.fetchall()


def fetch_rows_binary(session: Session, stmt: Select[Any], params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Rows of a PostgreSQL SELECT fetched in binary format, as dicts by column name.

    For rows carrying large ``bytea`` values (raw traces): in text format they come as
    hex and decoding it costs more CPU than analysing the passage. Values get the
    columns' own SQLAlchemy result processing, as through a session. The statement's
    bound values must need no bind processing (plain numbers, strings, intervals); the
    statement is compiled once, so build it once (its ``bindparam`` values come in ``params``).
    """
    dialect = session.get_bind().dialect
    compiled = compiled_once(stmt, dialect)
    raw = session.connection().connection.driver_connection
    with raw.cursor() as cursor:  # type: ignore[union-attr]
        cursor.execute(compiled.string, compiled.construct_params(dict(params)), binary=True)
        names = [d.name for d in cursor.description]
        processors = [
            column.type._cached_result_processor(dialect, description.type_code)
            for column, description in zip(stmt.selected_columns, cursor.description, strict=True)
        ]
        rows = cursor.fetchall()
    return [
        {
            name: (process(value) if process is not None else value)
            for name, process, value in zip(names, processors, row, strict=True)
        }
        for row in rows
    ]


def _parse_packed(data: bytes, kinds: Sequence[str]) -> list[np.ndarray]:
    """Fixed-width big-endian records, one after the other, as one numpy column per field."""
    record = np.dtype([(f"c{i}", _KINDS[kind][2]) for i, kind in enumerate(kinds)])
    if len(data) % record.itemsize:
        raise ValueError("packed rows do not divide into records")
    rows = np.frombuffer(data, dtype=record)
    columns = []
    for i, kind in enumerate(kinds):
        column = rows[f"c{i}"].astype(_KINDS[kind][3])
        if kind == "timestamp_us":
            column += _PG_EPOCH_OFFSET_US
        columns.append(column)
    return columns


def fetch_columns(
    session: Session,
    pg_sql: str,
    portable: Executable,
    kinds: Sequence[str],
    params: Mapping[str, Any],
) -> list[np.ndarray]:
    """Run a query and return its columns as numpy arrays (no NULLs allowed).

    ``pg_sql`` is a SELECT with ``%(name)s`` placeholders (bound from ``params``) whose
    columns are cast to the fixed-width types of ``kinds`` (`_KINDS`); ``portable`` is
    the same query as a statement with its own parameters, run elsewhere, where a
    ``timestamp_us`` column must already come out as integer microseconds since the
    Unix epoch.
    """
    if is_postgresql(session):
        raw = session.connection().connection.driver_connection
        with raw.cursor() as cursor:  # type: ignore[union-attr]
            cursor.execute(_packed_sql(pg_sql, kinds), dict(params), binary=True)
            return _parse_packed(_packed_bytes(cursor.fetchone()), kinds)
    return _rows_as_columns(session.execute(portable).all(), kinds)


def fetch_column_chunks(
    session: Session,
    pg_sql: str,
    portables: Sequence[Executable],
    kinds: Sequence[str],
    params: Sequence[Mapping[str, Any]],
) -> Iterator[tuple[int, list[np.ndarray]]]:
    """`fetch_columns` of several queries, as (position in ``params``, columns) when each is ready.

    On PostgreSQL they run as one ``UNION ALL`` of the packed queries, streamed row by row
    (psycopg's single-row mode). The planner may run the parts in parallel workers (a Parallel
    Append: each part's aggregate in one process), so the parts come in any order; and the
    server goes on with the next parts while the caller works on one, so the read and the
    computation on it overlap instead of following each other. ``pg_sql`` names its
    parameters as ``%(name)s``; each part's parameters get the suffix ``_<position>``.
    """
    if not is_postgresql(session):
        for i, portable in enumerate(portables):
            yield i, _rows_as_columns(session.execute(portable).all(), kinds)
        return
    packed = _packed_sql(pg_sql, kinds)
    parts, bound = [], {}
    for i, chunk_params in enumerate(params):
        part = packed
        for name in chunk_params:
            part = part.replace(f"%({name})s", f"%({name}_{i})s")
            bound[f"{name}_{i}"] = chunk_params[name]
        parts.append(f"SELECT {i} AS part, packed FROM ({part}) AS p{i}(packed)")
    raw = session.connection().connection.driver_connection
    with raw.cursor() as cursor:  # type: ignore[union-attr]
        # The leader only gathers: a part it ran itself would hold back the parts its workers
        # finished meanwhile (bench_damage_index's activation: 205.6 and 206.4 ms with the
        # leader reading too, 175.8 and 196.0 ms with it gathering only). For this query only;
        # the setting is local to the transaction anyway.
        cursor.execute(_LEADER_GATHERS_ONLY)
        previous = cursor.fetchone()[0]
        for i, data in cursor.stream(" UNION ALL ".join(parts), bound, binary=True):
            yield i, _parse_packed(_packed_bytes((data,)), kinds)
        cursor.execute("SELECT set_config('parallel_leader_participation', %s, true)", (previous,))


_LEADER_GATHERS_ONLY = (
    "SELECT current_setting('parallel_leader_participation'),"
    " set_config('parallel_leader_participation', 'off', true)"
)


def _packed_sql(pg_sql: str, kinds: Sequence[str]) -> str:
    # One bytea of fixed-width binary records, not a row per result: a Python step
    # per row is what this avoids (and string_agg costs the server less than
    # array_agg per column, and sends no length per value).
    record = " || ".join(f"{_KINDS[kind][1]}(c{i})" for i, kind in enumerate(kinds))
    names = ", ".join(f"c{i}" for i in range(len(kinds)))
    return f"SELECT string_agg({record}, ''::bytea) FROM ({pg_sql}) AS q({names})"


def _packed_bytes(row: Any) -> bytes:
    return b"" if row is None or row[0] is None else bytes(row[0])


def _rows_as_columns(rows: Sequence[Any], kinds: Sequence[str]) -> list[np.ndarray]:
    # A structured array, converted in C and exact: through one float64 table, integers past
    # 2^53 (a 64-bit cell key) would round.
    record = np.dtype([(f"c{i}", _KINDS[kind][3]) for i, kind in enumerate(kinds)])
    table = np.array([tuple(row) for row in rows], dtype=record)
    return [np.ascontiguousarray(table[f"c{i}"]) for i in range(len(kinds))]
