"""Prometheus text for ``GET /metrics``, computed from the database at each scrape.

Chosen over the client's multiprocess mode: the API, the in-process worker and any number
of ``shm worker`` processes (even on other hosts) write to one database, so reading the
figures there gives one consistent answer with no shared directory to manage.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily, Metric
from sqlalchemy.orm import Session

from app.alerts.indicators import SCORE_COLUMN
from app.analysis.f1_bridge import F1_MEASURED_PASSAGES, F1_MISMATCH_FRACTION, measured_against
from app.db.repositories import metrics as repo

#: Bucket bounds of the received -> processed latency, seconds.
LATENCY_BUCKETS_S = (0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0, 1800.0)
RULE_STATES = ("normal", "pending", "firing", "resolved", "no_data", "error")


class _DatabaseCollector:
    def __init__(self, session: Session, now: datetime) -> None:
        self.session, self.now = session, now

    def collect(self) -> Iterator[Metric]:
        yield from self._passages()
        yield from self._webhooks()
        yield from self._windows_and_rules()
        yield from self._f1()

    def _passages(self) -> Iterator[Metric]:
        received = CounterMetricFamily(
            "shm_passages_received", "Passages stored, per bridge.", labels=["bridge_id"]
        )
        processed = CounterMetricFamily("shm_passages_processed", "Passages processed.", labels=["bridge_id"])
        rejected = CounterMetricFamily(
            "shm_passages_rejected", "Passages rejected by processing.", labels=["bridge_id"]
        )
        depth = GaugeMetricFamily("shm_queue_depth", "Passages queued or being processed.")
        awaiting = GaugeMetricFamily(
            "shm_passages_awaiting_f1",
            "Passages held until their bridge's start-up f1 estimate is stable.",
            labels=["bridge_id"],
        )
        totals: dict[int, dict[str, int]] = {}
        for bridge_id, status, n in repo.passages_by_status(self.session):
            totals.setdefault(bridge_id, {})[status] = n
        unfinished = 0
        for bridge_id, counts in sorted(totals.items()):
            label = [str(bridge_id)]
            received.add_metric(label, sum(counts.values()))
            processed.add_metric(label, counts.get("processed", 0))
            rejected.add_metric(label, counts.get("rejected", 0))
            awaiting.add_metric(label, counts.get("awaiting_f1", 0))
            unfinished += counts.get("queued", 0) + counts.get("processing", 0)
        depth.add_metric([], unfinished)
        oldest = repo.oldest_unfinished_received_at(self.session)
        age = GaugeMetricFamily(
            "shm_queue_oldest_age_seconds", "Age of the oldest unfinished passage (0: none)."
        )
        age.add_metric([], max(0.0, (self.now - oldest).total_seconds()) if oldest else 0.0)
        cumulative, count, total = repo.processing_latency_buckets(self.session, LATENCY_BUCKETS_S)
        latency = HistogramMetricFamily(
            "shm_processing_latency_seconds", "Received to processed, per processed passage."
        )
        buckets = [(str(bound), n) for bound, n in zip(LATENCY_BUCKETS_S, cumulative, strict=True)]
        latency.add_metric([], [*buckets, ("+Inf", count)], sum_value=total)
        yield from (received, processed, rejected, awaiting, depth, age, latency)

    def _webhooks(self) -> Iterator[Metric]:
        attempts = CounterMetricFamily(
            "shm_webhook_attempts",
            "HTTP attempts per endpoint and outcome.",
            labels=["endpoint_id", "outcome"],
        )
        for endpoint_id, succeeded, n in repo.webhook_attempts(self.session):
            attempts.add_metric([str(endpoint_id), "success" if succeeded else "failure"], n)
        deliveries = GaugeMetricFamily(
            "shm_webhook_deliveries",
            "Outbox messages per status (failed: out of retries).",
            labels=["status"],
        )
        counts = dict(repo.deliveries_by_status(self.session))
        for status in ("pending", "delivered", "failed", "abandoned"):
            deliveries.add_metric([status], counts.get(status, 0))
        depth = GaugeMetricFamily("shm_webhook_outbox_depth", "Messages still to deliver.")
        depth.add_metric([], counts.get("pending", 0))
        oldest = repo.oldest_pending_delivery(self.session)
        age = GaugeMetricFamily(
            "shm_webhook_outbox_oldest_age_seconds", "Age of the oldest undelivered message."
        )
        age.add_metric([], max(0.0, (self.now - oldest).total_seconds()) if oldest else 0.0)
        yield from (attempts, deliveries, depth, age)

    def _windows_and_rules(self) -> Iterator[Metric]:
        di = GaugeMetricFamily(
            "shm_latest_di_percent", "DI of the newest window with one.", labels=["bridge_id"]
        )
        score = GaugeMetricFamily(
            "shm_latest_damage_score", "Calibrated damage score of the newest window.", labels=["bridge_id"]
        )
        for window in repo.latest_windows(self.session):
            if window.di_percent is not None:
                di.add_metric([str(window.bridge_id)], window.di_percent)
            if getattr(window, SCORE_COLUMN, None) is not None:
                score.add_metric([str(window.bridge_id)], float(getattr(window, SCORE_COLUMN)))
        rules = GaugeMetricFamily(
            "shm_alert_rules", "Enabled rules per state.", labels=["bridge_id", "state"]
        )
        firing = GaugeMetricFamily("shm_alert_rules_firing", "Enabled rules firing.", labels=["bridge_id"])
        per_bridge: dict[int, dict[str, int]] = {}
        for bridge_id, state, n in repo.rules_by_state(self.session):
            per_bridge.setdefault(bridge_id, {})[state] = n
        for bridge_id, counts in sorted(per_bridge.items()):
            for state in RULE_STATES:
                rules.add_metric([str(bridge_id), state], counts.get(state, 0))
            firing.add_metric([str(bridge_id)], counts.get("firing", 0))
        yield from (di, score, rules, firing)

    def _f1(self) -> Iterator[Metric]:
        """The f1 in use against the one the latest passages measure (`app.analysis.f1_bridge`)."""
        in_use = GaugeMetricFamily(
            "shm_f1_hz",
            "First natural frequency the MAF uses, Hz (absent while the bridge estimates it).",
            labels=["bridge_id", "source"],
        )
        estimating = GaugeMetricFamily(
            "shm_f1_estimating",
            "1 while the bridge is still estimating its f1 (no DAF yet).",
            labels=["bridge_id"],
        )
        measured = GaugeMetricFamily(
            "shm_f1_measured_hz",
            f"f1 measured over the latest {F1_MEASURED_PASSAGES} passages with one, Hz.",
            labels=["bridge_id"],
        )
        ratio = GaugeMetricFamily(
            "shm_f1_mismatch_ratio",
            "(measured f1 - f1 in use) / f1 in use; a wrong f1 biases every DAF.",
            labels=["bridge_id"],
        )
        warning = GaugeMetricFamily(
            "shm_f1_mismatch",
            f"1 when |shm_f1_mismatch_ratio| exceeds {F1_MISMATCH_FRACTION:g}, else 0.",
            labels=["bridge_id"],
        )
        recent = repo.recent_passage_f1_by_bridge(self.session, F1_MEASURED_PASSAGES)
        for bridge_id, f1_hz, source in repo.bridges_f1(self.session):
            label = [str(bridge_id)]
            estimating.add_metric(label, 1 if f1_hz is None else 0)
            if f1_hz is None:
                continue
            in_use.add_metric([str(bridge_id), source], f1_hz)
            comparison = measured_against(recent.get(bridge_id, []), f1_hz)
            if comparison is None:  # too few passages with an f1: no figure rather than a 0
                continue
            measured.add_metric(label, comparison.f1_hz)
            ratio.add_metric(label, comparison.difference_percent / 100.0)
            warning.add_metric(label, 1 if comparison.mismatch else 0)
        yield from (in_use, estimating, measured, ratio, warning)


def render(session: Session, now: datetime) -> bytes:
    """The exposition text (Prometheus text format 0.0.4)."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_DatabaseCollector(session, now))
    return generate_latest(registry)
