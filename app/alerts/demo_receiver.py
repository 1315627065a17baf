"""For ``shm demo``: a loopback webhook receiver that verifies each signature and prints the
event, and one call that registers it and an alert rule with the running service.

Wiring (app/demo.py, once the service answers and the bridge exists)::

    from app.alerts.demo_receiver import setup_demo_alerting
    alerting = setup_demo_alerting(base_url, bridge_id)   # prints what it created
    ...
    alerting.stop()

The demo's settings must allow loopback webhooks: ``Settings(..., webhook_allow_loopback=True)``
(or ``SHM_WEBHOOK_ALLOW_LOOPBACK=true``), or the service refuses the receiver's URL.
"""

from __future__ import annotations

import hmac
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx

from app.alerts import signing

#: Until the calibrated score exists, the demo's rule watches the DI: healthy windows of the
#: demo bridge sit well under this, the demo's crack well over it.
#: Signatures older than this are refused (replay protection, as the specification advises).
TOLERANCE_S = 300


def verify(secret: str, headers: dict[str, str], body: bytes) -> bool:
    """Whether one ``v1`` signature matches and the timestamp is recent."""
    try:
        msg_id, timestamp = headers["webhook-id"], int(headers["webhook-timestamp"])
        signatures = headers["webhook-signature"].split(" ")
    except (KeyError, ValueError):
        return False
    if abs(time.time() - timestamp) > TOLERANCE_S:
        return False
    expected = signing.sign(secret, msg_id, timestamp, body)
    return any(hmac.compare_digest(expected, candidate) for candidate in signatures)


@dataclass
class DemoReceiver:
    """A receiver on 127.0.0.1; ``secret`` is set once the endpoint is registered."""

    server: ThreadingHTTPServer
    secret: str = ""
    seen_ids: set[str] = field(default_factory=set)
    print_fn: Callable[[str], None] = print

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}/webhook"

    def handle(self, headers: dict[str, str], body: bytes) -> int:
        if not self.secret or not verify(self.secret, headers, body):
            self.print_fn("[webhook] REFUSED: bad or missing signature")
            return 401
        msg_id = headers["webhook-id"]
        if msg_id in self.seen_ids:
            return 204  # a retry of a message already shown: at-least-once delivery
        self.seen_ids.add(msg_id)
        event = json.loads(body)
        data = event.get("data", {})
        if event.get("type") == "test":
            self.print_fn(f"[webhook] test message {msg_id} (signature ok)")
            return 204
        window = data.get("window") or {}
        self.print_fn(
            f"[webhook] {data.get('bridge', {}).get('name')}: rule {data.get('rule', {}).get('name')!r} "
            f"{data.get('previous_state')} -> {str(data.get('state')).upper()}  "
            f"value {_number(data.get('value'))} vs threshold {_number(data.get('threshold'))}  "
            f"window {window.get('start')}  (signature ok, id {msg_id})"
        )
        return 204

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def start_receiver(print_fn: Callable[[str], None] = print, port: int = 0) -> DemoReceiver:
    """Serve on 127.0.0.1 (``port`` 0: any free one) in a daemon thread."""
    holder: list[DemoReceiver] = []

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

        def do_POST(self) -> None:
            body = self.rfile.read(int(self.headers.get("content-length", "0") or 0))
            status = holder[0].handle({k.lower(): v for k, v in self.headers.items()}, body)
            self.send_response(status)
            self.send_header("content-length", "0")
            self.end_headers()

    server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
    server.daemon_threads = True
    receiver = DemoReceiver(server, print_fn=print_fn)
    holder.append(receiver)
    threading.Thread(target=server.serve_forever, name="shm-demo-webhooks", daemon=True).start()
    return receiver


def setup_demo_alerting(
    base_url: str, bridge_id: int, *, print_fn: Callable[[str], None] = print, timeout_s: float = 10.0
) -> DemoReceiver:
    """Start the receiver, register it as an endpoint and create the demo's rule.

    The rule is ``damage_score`` with ``threshold: "auto"`` (the active baseline's calibrated
    threshold).
    """
    receiver = start_receiver(print_fn)
    with httpx.Client(base_url=base_url, timeout=timeout_s) as client:
        response = client.post(
            f"/v1/bridges/{bridge_id}/webhook-endpoints",
            json={"url": receiver.url, "description": "shm demo receiver"},
        )
        response.raise_for_status()
        endpoint = response.json()
        receiver.secret = endpoint["secret"]
        common = {"endpoint_ids": [endpoint["id"]], "for_windows": 1, "min_passages": 5}
        body: dict[str, object] = {"name": "demo: damage score", **common}
        rule = client.post(f"/v1/bridges/{bridge_id}/alert-rules", json=body)
        if rule.status_code == 409:  # a rerun of the demo: point the rule at this receiver
            listed = client.get(f"/v1/bridges/{bridge_id}/alert-rules", params={"limit": 200}).json()
            (existing,) = [r for r in listed["items"] if r["name"] == body["name"]]
            rule = client.patch(
                f"/v1/bridges/{bridge_id}/alert-rules/{existing['id']}",
                json={"endpoint_ids": [endpoint["id"]]},
            )
        rule.raise_for_status()
        created = rule.json()
        print_fn(
            f"[alerts] rule {created['name']!r} ({created['indicator']} >= {created['threshold']}) "
            f"-> webhook {receiver.url}, state {created['state']}"
        )
    return receiver


def _number(value: object) -> str:
    # A console line, not the payload: 3 significant digits say what the operator needs.
    return f"{value:.3g}" if isinstance(value, float) else str(value)
