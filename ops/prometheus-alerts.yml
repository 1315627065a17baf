# Example Prometheus alerting rules for the bridge DAF monitor (scrape GET /metrics).
# The service's own alert rules (webhooks) watch the damage index; these watch the service.
groups:
  - name: shm-service
    rules:
      - alert: ShmQueueBacklog
        expr: shm_queue_oldest_age_seconds > 600
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "Passages wait over 10 min for the worker (oldest {{ $value | humanizeDuration }})"
      - alert: ShmPassagesRejected
        expr: increase(shm_passages_rejected_total[1h]) / clamp_min(increase(shm_passages_received_total[1h]), 1) > 0.1
        for: 15m
        labels: {severity: warning}
        annotations:
          summary: "Bridge {{ $labels.bridge_id }}: over 10 % of passages rejected by processing"
      - alert: ShmNoPassages
        expr: increase(shm_passages_processed_total[2h]) == 0
        for: 30m
        labels: {severity: warning}
        annotations:
          summary: "Bridge {{ $labels.bridge_id }}: no passage processed for 2 h (vendor or sensor outage?)"
      - alert: ShmWebhooksFailing
        expr: shm_webhook_outbox_oldest_age_seconds > 900 or increase(shm_webhook_deliveries{status="failed"}[1d]) > 0
        labels: {severity: critical}
        annotations:
          summary: "Alert webhooks are not getting through: operators may not hear of damage"
      - alert: ShmDamageRuleFiring
        expr: shm_alert_rules_firing > 0
        labels: {severity: critical}
        annotations:
          summary: "Bridge {{ $labels.bridge_id }}: {{ $value }} damage alert rule(s) firing"
      - alert: ShmDamageIndexHigh
        expr: shm_latest_di_percent > 40
        for: 1h
        labels: {severity: warning}
        annotations:
          summary: "Bridge {{ $labels.bridge_id }}: latest DI {{ $value | printf \"%.1f\" }} %"
      - alert: ShmF1Mismatch
        expr: shm_f1_mismatch_ratio and on(bridge_id) (shm_f1_mismatch == 1)
        for: 1h
        labels: {severity: warning}
        annotations:
          summary: "Bridge {{ $labels.bridge_id }}: measured f1 differs from the f1 in use by {{ $value | humanizePercentage }}; every DAF is biased, check the registration"
      - alert: ShmF1StillEstimating
        expr: shm_f1_estimating == 1 and shm_passages_awaiting_f1 > 500
        for: 6h
        labels: {severity: warning}
        annotations:
          summary: "Bridge {{ $labels.bridge_id }}: f1 estimate not stable after 500 passages (tails too short or noisy); give an f1 with shm reprocess --f1-hz"
