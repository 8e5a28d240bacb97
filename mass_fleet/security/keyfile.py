"""The MAVLink signing key in PX4's key-file format, so one file serves the stub and a real PX4.

PX4 (>= 1.17, ``src/modules/mavlink/mavlink_signing_storage.cpp``, docs
``mavlink/message_signing.md``) keeps ``/mavlink/mavlink-signing-key.bin`` on the SD card: 40
bytes, the 32-byte secret key, then the timestamp as a little-endian ``uint64`` in MAVLink
signing units (10 µs since 2015-01-01 UTC), mode 0600. A non-zero key or timestamp turns signing
on at boot; the timestamp is the lowest one PX4 will sign with.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from mass_fleet.errors import MassFleetError

KEY_FILE_NAME = "mavlink-signing-key.bin"
KEY_BYTES = 32
KEY_FILE_BYTES = KEY_BYTES + 8
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000


class SecretsError(MassFleetError):
    """A fleet secret that is missing or unusable; the message names the file and the problem."""


def signing_timestamp(unix_s: float | None = None) -> int:
    """A MAVLink signing timestamp (10 µs units since 2015-01-01 UTC) for ``unix_s`` (default: now)."""
    now = time.time() if unix_s is None else unix_s
    return max(0, int((now - EPOCH_2015_UNIX_S) * TICKS_PER_S))


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink 2 secret key and the timestamp stored with it."""

    key: bytes = field(repr=False)
    timestamp: int = 0

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise SecretsError(f"a MAVLink signing key has {KEY_BYTES} bytes, not {len(self.key)}")
        if not 0 <= self.timestamp < 1 << 64:
            raise SecretsError(f"signing timestamp {self.timestamp} does not fit a uint64")

    def to_bytes(self) -> bytes:
        """The 40 bytes of PX4's key file."""
        return self.key + struct.pack("<Q", self.timestamp)

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "signing key") -> SigningKey:
        if len(data) != KEY_FILE_BYTES:
            raise SecretsError(f"{source} has {len(data)} bytes; PX4's key file has {KEY_FILE_BYTES} "
                               f"(32-byte key + 8-byte little-endian timestamp)")
        key = data[:KEY_BYTES]
        if not any(key):
            raise SecretsError(f"{source} holds an all-zero key (PX4 reads that as signing off)")
        return cls(key, struct.unpack("<Q", data[KEY_BYTES:])[0])

    @classmethod
    def read(cls, path: Path) -> SigningKey:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise SecretsError(f"no MAVLink signing key file {path}") from None
        except OSError as exc:
            raise SecretsError(f"cannot read {path}: {exc.strerror or exc}") from None
        return cls.from_bytes(data, str(path))
