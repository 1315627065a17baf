"""Views of damage-index windows kept between requests, keyed by the window row's version.

Why: ``GET /damage-index`` over a year fetched and converted 365 stored rows (about 8,000
values) and built a view of each, every time, although between two reads of a bridge's
year the worker rewrites a window or two (the current day's) and nothing else. A view
depends only on its window's row and on the page's score threshold, so a view made
earlier stands while the row's version (`app.db.repositories.windows.WindowVersion`) and
the threshold are the same; a reader then fetches two small columns a window and only the
rows that changed (`app.services.views.damage_index_page`).

Not shared state in the scale-out sense: each process keeps its own, every entry is checked
against the database on each read, and a process that starts empty answers the same, only
slower. Bounded: the least recently used entries go first.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from typing import Generic, TypeVar

from app.db.repositories.windows import WindowVersion

View = TypeVar("View")

#: (bridge id, window start in microseconds since the epoch): one entry a window, its latest
#: view replacing the earlier ones.
WindowKey = tuple[int, int]
#: What a view was made from besides its row's columns: the row's version and the page's
#: score threshold. A kept view stands only for the same stamp.
ViewStamp = tuple[WindowVersion, float | None]

#: Windows kept per process: 55 bridge-years of daily windows, about 43 MB (a kept view takes
#: about 2.1 KB: `bench/bench_damage_index.py` prints it).
DEFAULT_MAX_WINDOWS = 20_000


class WindowViewCache(Generic[View]):
    """A bounded, thread-safe LRU map from a window to its latest view and that view's stamp.

    The API runs reads in a thread pool, so lookups and stores take a lock; both are a dict
    operation a window. Views handed out are shared between requests: read-only.
    """

    def __init__(self, max_windows: int = DEFAULT_MAX_WINDOWS) -> None:
        if max_windows < 1:
            raise ValueError(f"max_windows must be at least 1, got {max_windows}")
        self.max_windows = max_windows
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict[WindowKey, tuple[ViewStamp, View]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def get_many(self, keys: Sequence[WindowKey], stamps: Sequence[ViewStamp]) -> list[View | None]:
        """The view of each window made under its stamp, None where none is kept (each
        found one becomes the newest)."""
        found: list[View | None] = []
        with self._lock:
            entries = self._entries
            for key, stamp in zip(keys, stamps, strict=True):
                entry = entries.get(key)
                if entry is not None and entry[0] == stamp:
                    entries.move_to_end(key)
                    found.append(entry[1])
                else:
                    found.append(None)
            n_hits = len(found) - found.count(None)
            self.hits += n_hits
            self.misses += len(found) - n_hits
        return found

    def put_many(self, items: Iterable[tuple[WindowKey, ViewStamp, View]]) -> None:
        """Keep these views, dropping the least recently used windows beyond `max_windows`."""
        with self._lock:
            for key, stamp, view in items:
                self._entries[key] = (stamp, view)
                self._entries.move_to_end(key)
            while len(self._entries) > self.max_windows:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
