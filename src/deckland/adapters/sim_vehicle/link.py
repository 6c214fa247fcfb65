"""pymavlink I/O of the simulated vehicle: connection, signing, counters, message intervals.

:class:`MavlinkLink` opens any pymavlink connection string (MAVLink 2, dialect
``ardupilotmega``), optionally signs outgoing messages and checks incoming signatures
(``--require-signing`` drops unsigned and wrongly signed ones), drains incoming messages without
blocking and counts what it ignored. :class:`StreamScheduler` keeps the per-message intervals set
with MAV_CMD_SET_MESSAGE_INTERVAL (pure: fake time in tests).
"""

from __future__ import annotations

import logging
import math
import os
import socket
from collections import Counter
from typing import Any

log = logging.getLogger(__name__)


def import_mavutil() -> Any:
    """Pymavlink's ``mavutil`` with MAVLink 2 selected (raises naming the extra if missing)."""
    os.environ["MAVLINK20"] = "1"
    try:
        from pymavlink import mavutil
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "deckland sim-vehicle needs pymavlink: pip install 'deckland[mavlink]'") from exc
    return mavutil


class MavlinkLink:
    """One MAVLink connection.

    Args:
        url: pymavlink connection string (``tcpin:127.0.0.1:5760``, ``udpout:...``, ...).
        source_system: Our system id.
        source_component: Our component id.
        signing_key: 32-byte MAVLink 2 signing key (None: no signing).
        require_signing: Drop unsigned messages (needs ``signing_key``).
        link_id: Signing link id of our outgoing stream.
    """

    def __init__(self, url: str, *, source_system: int = 1, source_component: int = 1,
                 signing_key: bytes | None = None, require_signing: bool = False,
                 link_id: int = 0) -> None:
        if require_signing and signing_key is None:
            raise ValueError("--require-signing: needs --signing-key")
        mavutil = import_mavutil()
        self.mavutil = mavutil
        self.url = url
        try:
            self.conn = mavutil.mavlink_connection(
                url, source_system=source_system, source_component=source_component,
                dialect="ardupilotmega", autoreconnect=True)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--mavlink: cannot open {url!r}: {exc}") from None
        self.mav = self.conn.mav
        self.counters: Counter[str] = Counter()
        self.require_signing = require_signing
        self.signing = signing_key is not None
        if signing_key is not None:
            accept_unsigned = not require_signing

            def allow(_mav: Any, _msg_id: int) -> bool:
                return accept_unsigned

            self.conn.setup_signing(signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=allow, link_id=link_id)

    def _reap_closed_tcp_client(self) -> None:
        """``tcpin``: when the client hung up, listen again (pymavlink keeps the dead socket)."""
        port = getattr(self.conn, "port", None)
        listen = getattr(self.conn, "listen", None)
        if port is None or listen is None:
            return
        try:
            peek = port.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            peek = b""
        if peek == b"":
            port.close()
            self.conn.port = None
            self.conn.fd = listen.fileno()
            self.counters["tcp_client_disconnects"] += 1
            log.info("MAVLink TCP client disconnected; listening again")

    def receive(self, max_messages: int = 500) -> list[Any]:
        """All messages waiting (non-blocking); BAD_DATA and rejected ones are counted only."""
        self._reap_closed_tcp_client()
        out: list[Any] = []
        for _ in range(max_messages):
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError) as exc:
                self.counters["receive_errors"] += 1
                log.debug("receive error: %s", exc)
                break
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason.lower():
                    self.counters["unsigned_or_bad_signature_dropped"] += 1
                else:
                    self.counters["malformed_or_unknown"] += 1
                continue
            self.counters["received"] += 1
            out.append(msg)
        return out

    def send(self, msg: Any) -> None:
        """Send one message (errors are counted, never raised: the peer may be gone)."""
        try:
            self.mav.send(msg)
        except OSError as exc:
            self.counters["send_errors"] += 1
            log.debug("send error: %s", exc)

    def forward_raw(self, msg: Any) -> None:
        """Forward a received message unchanged (its own header and signature)."""
        try:
            self.conn.write(msg.get_msgbuf())
        except OSError as exc:
            self.counters["send_errors"] += 1
            log.debug("forward error: %s", exc)

    def signing_counts(self) -> dict[str, int]:
        """Pymavlink's signing counters (rejected unsigned, bad signatures, ...)."""
        s = self.mav.signing
        return {"signing_reject": int(s.reject_count), "signing_bad": int(s.badsig_count),
                "signing_good": int(s.goodsig_count)}

    def close(self) -> None:
        """Close the connection."""
        try:
            self.conn.close()
        except (OSError, AttributeError):  # pymavlink's tcp client after its peer went away
            pass


class StreamScheduler:
    """Per-message stream periods and their next due times (world seconds).

    Args:
        default_hz: Messages streamed by default (id -> rate, Hz).
        available: Message ids this vehicle can stream at all.
    """

    def __init__(self, default_hz: dict[int, float], available: set[int]) -> None:
        self.default_hz = dict(default_hz)
        self.available = set(available)
        self.period_s: dict[int, float] = {i: 1.0 / hz for i, hz in default_hz.items() if hz > 0}
        self._next: dict[int, float] = {}

    def set_interval(self, msg_id: int, interval_us: float, t_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else the period in us.

        Returns:
            False if the message cannot be streamed or the interval is not valid.
        """
        if msg_id not in self.available or not math.isfinite(interval_us):
            return False
        if interval_us == -1:
            self.period_s.pop(msg_id, None)
        elif interval_us == 0:
            hz = self.default_hz.get(msg_id, 0.0)
            if hz > 0:
                self.period_s[msg_id] = 1.0 / hz
            else:
                self.period_s.pop(msg_id, None)
        elif interval_us > 0:
            self.period_s[msg_id] = max(interval_us * 1e-6, 1e-3)
        else:
            return False
        self._next[msg_id] = t_s
        return True

    def due(self, t_s: float) -> list[int]:
        """Ids due at ``t_s`` (their next due time advances by one period, no burst catch-up)."""
        out = []
        for msg_id, period in self.period_s.items():
            nxt = self._next.get(msg_id, t_s)
            if t_s + 1e-9 >= nxt:
                out.append(msg_id)
                nxt += period
                if nxt < t_s:  # fell behind (a stall): restart from now
                    nxt = t_s + period
                self._next[msg_id] = nxt
        return out

    def next_due_s(self) -> float:
        """Earliest next due time, seconds (inf if nothing streams)."""
        return min(self._next.values(), default=math.inf)
