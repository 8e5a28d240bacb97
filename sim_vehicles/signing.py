"""MAVLink 2 message signing with PX4's rules (PX4 >= 1.17, docs/en/mavlink/message_signing.md).

No key: nothing is signed and everything is accepted (the default, as before). A key: every link
of the vehicle signs all it sends and drops unsigned or badly signed frames, except the
allow-list HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE and COLLISION; drops are counted per vehicle.

The key file is PX4's ``/mavlink/mavlink-signing-key.bin``: 40 bytes, the 32-byte secret key
then the timestamp as a little-endian uint64 in 10 µs units since 2015-01-01 UTC; all zero means
"signing off". The same file can go on a PX4 SD card.

Verification order is the MAVLink C library's (which PX4 runs): signature first, then the
replay rule per (link id, sysid, compid) stream (timestamps must increase; a new stream may lag
our clock by at most 60 s). pymavlink's own ``check_signature`` records a stream's timestamp
before checking the signature, so one forged frame carrying a far-future timestamp would lock the
real sender out; it is replaced here. Outgoing timestamps never fall behind the wall clock (pymavlink
only adds 1 per frame, so after a minute a new receiver would reject a long-running sender).
"""

from __future__ import annotations

import hashlib
import struct
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

KEY_BYTES = 32
KEY_FILE_BYTES = 40
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000
"""Signing timestamps count 10 µs."""
NEW_STREAM_MAX_LAG = 60 * TICKS_PER_S
PX4_UNSIGNED_ALLOWED = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
    mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE, mavlink.MAVLINK_MSG_ID_COLLISION,
})
REJECTED_REASON = "Invalid signature"
"""pymavlink's BAD_DATA reason for a frame our accept callback refused (already counted)."""


class SigningKeyError(ValueError):
    """A key file that cannot be used; the message names the file and what is wrong."""


def now_ticks() -> int:
    """Wall-clock time as a signing timestamp."""
    return max(0, int((time.time() - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def read_key_file(path: str | Path) -> tuple[bytes, int]:
    """(secret key, timestamp) from a PX4 key file; raises SigningKeyError."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise SigningKeyError(f"cannot read signing key file {path}: {err.strerror or err}") from None
    if len(data) != KEY_FILE_BYTES:
        raise SigningKeyError(f"signing key file {path} has {len(data)} bytes; PX4's format is {KEY_FILE_BYTES} "
                              f"(32-byte key + 8-byte little-endian timestamp)")
    key, timestamp = data[:KEY_BYTES], struct.unpack("<Q", data[KEY_BYTES:])[0]
    if not any(key):
        raise SigningKeyError(f"signing key file {path} holds an all-zero key (PX4 reads that as signing off)")
    return key, timestamp


class LinkSigning:
    """Signing state of one link's pymavlink codec; verdicts are counted in the vehicle's counters.

    Counters: ``rx_rejected_unsigned``, ``rx_rejected_bad_signature`` (bad signature or replay),
    ``rx_accepted_unsigned`` (allow-listed), ``rx_signed_ok``.
    """

    def __init__(self, mav: Any, counters: Counter[str], link_id: int,
                 allowed_unsigned: frozenset[int] = PX4_UNSIGNED_ALLOWED) -> None:
        self.mav = mav
        self.counters = counters
        self.link_id = link_id
        self.allowed_unsigned = allowed_unsigned
        self._signature_failed = False
        mav.check_signature = self._check
        mav.signing.allow_unsigned_callback = self._allow

    @property
    def enabled(self) -> bool:
        return self.mav.signing.secret_key is not None

    def enable(self, key: bytes, timestamp: int = 0) -> None:
        signing = self.mav.signing
        signing.secret_key = bytes(key)
        signing.sign_outgoing = True
        signing.link_id = self.link_id
        signing.timestamp = max(int(timestamp), now_ticks())
        signing.stream_timestamps = {}

    def disable(self) -> None:
        signing = self.mav.signing
        signing.secret_key = None
        signing.sign_outgoing = False
        signing.stream_timestamps = {}

    def before_send(self) -> None:
        """Keep our outgoing timestamp at or ahead of the wall clock."""
        signing = self.mav.signing
        if signing.sign_outgoing:
            now = now_ticks()
            if signing.timestamp < now:
                signing.timestamp = now

    def _check(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        signing = self.mav.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self._signature_failed = True
            return False
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if (last is not None and timestamp <= last) or (last is None and timestamp + NEW_STREAM_MAX_LAG < signing.timestamp):
            self._signature_failed = True
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        self.counters["rx_signed_ok"] += 1
        return True

    def _allow(self, _mav: Any, msg_id: int) -> bool:
        """pymavlink asks this for every frame without a valid signature."""
        failed, self._signature_failed = self._signature_failed, False
        if msg_id in self.allowed_unsigned:
            self.counters["rx_accepted_unsigned"] += 1
            return True
        self.counters["rx_rejected_bad_signature" if failed else "rx_rejected_unsigned"] += 1
        return False


def rejects(counters: Counter[str]) -> int:
    """Frames dropped for their signature (unsigned, bad or replayed)."""
    return counters["rx_rejected_unsigned"] + counters["rx_rejected_bad_signature"]


class VehicleSigning:
    """One vehicle's links switched together, and PX4's SETUP_SIGNING rules.

    SETUP_SIGNING (256) reaches this only if the link let it through: unsigned only while signing
    is off (it is not on the allow-list). It is refused while armed; a non-zero key enables or
    changes signing on every link, an all-zero key and timestamp disables it. Never forwarded.
    The stub does not write the new key back to the file.
    """

    def __init__(self, links: list[LinkSigning]) -> None:
        self.links = links

    @property
    def enabled(self) -> bool:
        return any(link.enabled for link in self.links)

    def enable(self, key: bytes, timestamp: int = 0) -> None:
        for link in self.links:
            link.enable(key, timestamp)

    def setup_signing(self, msg: Any, armed: bool, counters: Counter[str], notify: Callable[[str], None]) -> None:
        """Apply one SETUP_SIGNING; ``notify(text)`` answers before the change (so with the old key)."""
        if armed:
            counters["setup_signing_refused_armed"] += 1
            notify("SETUP_SIGNING rejected: vehicle armed")
            return
        key = bytes(msg.secret_key)
        if not any(key) and msg.initial_timestamp == 0:
            counters["setup_signing_disabled"] += 1
            notify("MAVLink signing disabled")
            for link in self.links:
                link.disable()
            return
        counters["setup_signing_enabled"] += 1
        notify("MAVLink signing enabled")
        self.enable(key, int(msg.initial_timestamp))
