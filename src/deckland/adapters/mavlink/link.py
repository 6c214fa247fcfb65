"""The MAVLink connection: heartbeat, autopilot lock, signing, filtering and counters.

pymavlink does the framing (extra ``mavlink``). This module is the only one that imports it.
Security (issue 9): once locked onto the first autopilot HEARTBEAT, only messages from that
(system, component) are handed on; everything else is dropped and counted. With a signing key,
unsigned, wrongly signed and replayed messages are dropped and counted apart (the signature is
checked before the replay window is advanced, so a forged packet cannot push the window forward).
"""

from __future__ import annotations

import hashlib
import logging
import os
import select
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.dialect import Dialect

_LOG = logging.getLogger(__name__)

#: Types that are never an autopilot even when their HEARTBEAT names one.
_NOT_VEHICLE_TYPES = {
    ids.MAV_TYPE_GCS, ids.MAV_TYPE_ONBOARD_CONTROLLER, ids.MAV_TYPE_GIMBAL, ids.MAV_TYPE_ADSB,
    ids.MAV_TYPE_CAMERA,
}

#: A new signed stream may start at most this far (10 us units: 60 s) behind our timestamp.
_NEW_STREAM_WINDOW = 60 * 100_000


#: Consecutive "old" sequence numbers after which the stream is taken as restarted.
_RESYNC_AFTER = 16


class MavlinkConnectionError(ConnectionError):
    """The link could not be opened, or no autopilot answered."""


def require_mavutil() -> Any:
    """The ``mavutil`` module of pymavlink, with MAVLink 2 selected.

    Raises:
        ImportError: Naming the ``mavlink`` extra when pymavlink is not installed.
    """
    os.environ.setdefault("MAVLINK20", "1")  # read by pymavlink when it picks the dialect
    try:
        from pymavlink import mavutil
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "deckland's MAVLink adapter needs pymavlink: pip install 'deckland[mavlink]'"
        ) from exc
    return mavutil


def load_signing_key(path: str | Path) -> bytes:
    """A MAVLink 2 signing key from a file: 32 raw bytes, or 64 hex characters.

    Used by both ends (``fly --connect`` and ``sim-vehicle``).

    Raises:
        ValueError: If the file cannot be read or holds neither (naming the option, the file
            and what it holds).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"--signing-key: cannot read {str(p)!r}: {exc.strerror}") from None
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(
        f"--signing-key {str(p)!r}: expected 32 raw bytes or 64 hex characters, "
        f"got {len(data)} bytes"
    )


@dataclass
class LinkCounters:
    """What the link received and what it dropped (logged at the end of a flight).

    Attributes:
        received: Every parsed message (good or bad).
        accepted: Messages from the locked autopilot handed on.
        foreign: Messages from another (system, component), dropped.
        unknown: Messages of an id the dialect does not know, dropped.
        malformed: Bad CRC, bad prefix, truncated: dropped.
        out_of_order: Older or repeated sequence numbers from the autopilot, dropped.
        unsigned: Unsigned messages while signing is on, dropped.
        bad_signature: Signed with another key (or corrupted), dropped.
        replayed: Signed correctly but with an old time stamp (replay), dropped.
        link_errors: Socket errors while reading.
    """

    received: int = 0
    accepted: int = 0
    foreign: int = 0
    unknown: int = 0
    malformed: int = 0
    out_of_order: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    link_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        """``link_*`` columns."""
        return {f"link_{f.name}": int(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class Received:
    """A message accepted from the autopilot, stamped with the companion's receive clock."""

    t_s: float
    msg: Any


@dataclass(frozen=True)
class AutopilotLock:
    """The autopilot this link listens to."""

    system: int
    component: int
    dialect: Dialect


class MavlinkLink:
    """A pymavlink connection as the companion computer sees it.

    Args:
        url: pymavlink connection string (``udpin:``, ``udpout:``, ``tcp:``, serial device).
        source_system: Our system id (the contract: 1, the autopilot's).
        source_component: Our component id (191, MAV_COMP_ID_ONBOARD_COMPUTER).
        signing_key: 32-byte MAVLink 2 signing key, or None (no signing).
        link_id: Signing link id.
        clock: Monotonic clock, seconds (injectable for tests).

    Raises:
        MavlinkConnectionError: If the connection cannot be opened (naming the URL).
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = 1,
        source_component: int = ids.MAV_COMP_ID_ONBOARD_COMPUTER,
        signing_key: bytes | None = None,
        link_id: int = 0,
        clock: Any = time.monotonic,
    ) -> None:
        if not isinstance(url, str) or not url:
            raise ValueError(f"url: expected a pymavlink connection string, got {url!r}")
        if not 1 <= int(source_system) <= 255:
            raise ValueError(f"source_system: must be in [1, 255], got {source_system!r}")
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"signing_key: must be 32 bytes, got {len(signing_key)}")
        mavutil = require_mavutil()
        self.url = url
        self.clock = clock
        self.counters = LinkCounters()
        self.lock: AutopilotLock | None = None
        self._last_seq: int | None = None
        self._disorder_streak = 0
        self._last_heartbeat_s = -1e9
        self._sig_failed = False
        try:
            self.conn = mavutil.mavlink_connection(
                url, source_system=int(source_system), source_component=int(source_component),
                dialect="ardupilotmega", autoreconnect=False, retries=1,
            )
        except Exception as exc:  # pymavlink raises socket and serial errors of many kinds
            raise MavlinkConnectionError(f"cannot open MAVLink connection {url!r}: {exc}") from exc
        self.signing = signing_key is not None
        if signing_key is not None:
            self.conn.setup_signing(
                signing_key, sign_outgoing=True,
                allow_unsigned_callback=self._allow_unsigned, link_id=int(link_id),
            )
            self.conn.mav.check_signature = self._check_signature

    # --- signing ----------------------------------------------------------------------------

    def _allow_unsigned(self, _mav: Any, _msg_id: int) -> bool:
        if self._sig_failed:  # called after a failed signature too: counted there already
            self._sig_failed = False
            return False
        self.counters.unsigned += 1
        return False

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        signing = self.conn.mav.signing
        h = hashlib.new("sha256")
        h.update(signing.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            self.counters.bad_signature += 1
            self._sig_failed = True
            return False
        tlow, thigh = self.conn.mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        key = (msgbuf[-13], src_system, src_component)
        last = signing.stream_timestamps.get(key)
        if (last is not None and timestamp <= last) or (
            last is None and timestamp + _NEW_STREAM_WINDOW < signing.timestamp
        ):
            self.counters.replayed += 1
            self._sig_failed = True
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    # --- sending ----------------------------------------------------------------------------

    @property
    def mav(self) -> Any:
        """The pymavlink encoder (``*_send`` methods)."""
        return self.conn.mav

    def send_heartbeat_if_due(self, now_s: float | None = None, period_s: float = 1.0) -> None:
        """Our HEARTBEAT (onboard controller) at 1 Hz."""
        now = self.clock() if now_s is None else now_s
        if now - self._last_heartbeat_s < period_s:
            return
        self._last_heartbeat_s = now
        try:
            self.conn.mav.heartbeat_send(
                ids.MAV_TYPE_ONBOARD_CONTROLLER, ids.MAV_AUTOPILOT_INVALID, 0, 0,
                ids.MAV_STATE_ACTIVE,
            )
        except OSError as exc:
            self.counters.link_errors += 1
            _LOG.debug("heartbeat send failed: %s", exc)

    # --- receiving --------------------------------------------------------------------------

    def wait_readable(self, timeout_s: float) -> None:
        """Block until bytes are waiting or ``timeout_s`` passes."""
        if timeout_s <= 0.0:
            return
        fd = getattr(self.conn, "fd", None)
        if fd is None:
            time.sleep(min(timeout_s, 0.002))
            return
        try:
            select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):
            time.sleep(min(timeout_s, 0.002))

    def poll(self) -> list[Received]:
        """Every message waiting now that comes from the locked autopilot (never blocks)."""
        out: list[Received] = []
        while True:
            try:
                msg = self.conn.recv_msg()
            except OSError as exc:
                self.counters.link_errors += 1
                _LOG.debug("MAVLink read failed on %s: %s", self.url, exc)
                break
            except Exception as exc:  # a parser error on garbage: count it and go on
                self.counters.malformed += 1
                _LOG.debug("MAVLink parse error on %s: %s", self.url, exc)
                continue
            if msg is None:
                break
            r = self._filter(msg)
            if r is not None:
                out.append(r)
        return out

    def _filter(self, msg: Any) -> Received | None:
        now = self.clock()
        c = self.counters
        c.received += 1
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "signature" not in reason.lower():
                c.malformed += 1
            return None
        if mtype.startswith("UNKNOWN") or msg.get_msgId() < 0:
            c.unknown += 1
            return None
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.lock is None:
            if mtype == "HEARTBEAT" and self._is_autopilot(msg):
                self.lock = AutopilotLock(src[0], src[1], Dialect.from_heartbeat(msg.autopilot))
                _LOG.info(
                    "locked onto %s autopilot system %d component %d on %s",
                    self.lock.dialect.autopilot.value, src[0], src[1], self.url,
                )
            else:
                c.foreign += 1
                return None
        elif src != (self.lock.system, self.lock.component):
            c.foreign += 1
            return None
        seq = int(msg.get_seq())
        if self._last_seq is not None:
            diff = (seq - self._last_seq) % 256
            if (diff == 0 or diff >= 128) and self._disorder_streak < _RESYNC_AFTER:
                c.out_of_order += 1
                self._disorder_streak += 1
                return None
        self._disorder_streak = 0
        self._last_seq = seq
        c.accepted += 1
        return Received(now, msg)

    @staticmethod
    def _is_autopilot(msg: Any) -> bool:
        return msg.autopilot in (ids.MAV_AUTOPILOT_PX4, ids.MAV_AUTOPILOT_ARDUPILOTMEGA) and (
            msg.type not in _NOT_VEHICLE_TYPES
        )

    def wait_for_autopilot(self, timeout_s: float) -> tuple[AutopilotLock, list[Received]]:
        """Send our heartbeat and wait for the first autopilot HEARTBEAT.

        Returns:
            The lock and the messages received with and after it.

        Raises:
            MavlinkConnectionError: If none arrives within ``timeout_s`` (naming the URL).
        """
        deadline = self.clock() + timeout_s
        got: list[Received] = []
        while self.lock is None:
            now = self.clock()
            if now >= deadline:
                raise MavlinkConnectionError(
                    f"no autopilot HEARTBEAT on {self.url} within {timeout_s:g} s "
                    f"(received {self.counters.received} messages: {self.counters.as_dict()})"
                )
            self.send_heartbeat_if_due(now)
            self.wait_readable(min(0.1, deadline - now))
            got.extend(self.poll())
        return self.lock, got

    def close(self) -> None:
        """Close the connection."""
        try:
            self.conn.close()
        except Exception:  # closing a dead socket must not mask the real error
            _LOG.debug("close failed", exc_info=True)
