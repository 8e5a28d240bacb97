"""Seeded generator of hostile MAVLink input, shared by the CI fuzz test and the 10^6 benchmark.

Pure (bytes out, no sockets). Mixes CRC-valid frames with absurd field values (NaN, inf, 3e38,
wrong targets, unknown commands, MAVLink 1 framing) and corrupted frames (bit flips, truncation,
garbage, spliced headers, unknown message ids). CRC-valid frames never carry commands that
legitimately change the flight state (arm, mode, takeoff, PARAM_SET), so after fuzzing every
vehicle must still fly a setpoint.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator

from pymavlink.dialects.v20 import common as mavlink

WEIRD = [math.nan, math.inf, -math.inf, 3.0e38, -3.0e38, 1e-45, 0.0, -0.0, 1e9, 1.0, -1.0]
SAFE_COMMANDS = [510, 512, 520, 410, 519, 246, 31000, 0, 65535, 300, 178, 179]


def _weird(rng: random.Random) -> float:
    return rng.choice(WEIRD) if rng.random() < 0.6 else rng.uniform(-1e6, 1e6)


def _valid_frame(rng: random.Random, mav: mavlink.MAVLink, sysids: list[int]) -> bytes:
    target = rng.choice(sysids + [0, 0, 77, 255])
    kind = rng.randrange(7)
    if kind == 0:
        msg = mavlink.MAVLink_set_position_target_local_ned_message(
            rng.randrange(2**32), target, rng.choice([0, 1, 5]), rng.choice([1, 1, 8, 7, 0, 255]),
            rng.randrange(2**16), *[_weird(rng) for _ in range(11)])
    elif kind == 1:
        msg = mavlink.MAVLink_command_long_message(target, rng.choice([0, 1, 9]), rng.choice(SAFE_COMMANDS),
                                                   rng.randrange(256), *[_weird(rng) for _ in range(7)])
    elif kind == 2:
        msg = mavlink.MAVLink_ping_message(rng.randrange(2**64), rng.randrange(2**32), rng.choice([0, target]), 0)
    elif kind == 3:
        msg = mavlink.MAVLink_timesync_message(rng.randrange(-2**63, 2**63), rng.randrange(-2**63, 2**63))
    elif kind == 4:
        name = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(0, 17)))
        msg = mavlink.MAVLink_param_request_read_message(target, 1, name, rng.randrange(-32768, 32768))
    elif kind == 5:
        payload = [rng.randrange(256) for _ in range(251)]
        msg = mavlink.MAVLink_file_transfer_protocol_message(0, target, 1, payload)
    else:
        msg = mavlink.MAVLink_heartbeat_message(rng.randrange(256), rng.randrange(256), rng.randrange(256),
                                                rng.randrange(2**32), rng.randrange(256), rng.randrange(256))
    mav.srcSystem = rng.choice([245, 1, 2, 0, 190]) if rng.random() < 0.2 else 245
    mav.srcComponent = rng.choice([190, 1, 0])
    return msg.pack(mav)


def _mavlink1(frame: bytes) -> bytes:
    """Re-frame a v2 frame as MAVLink 1 (0xFE, 8-bit msgid); CRC is left as is, usually wrong."""
    if len(frame) < 12 or frame[0] != 0xFD:
        return frame
    length = frame[1]
    payload = frame[10:10 + length]
    header = struct.pack("<BBBBBB", 0xFE, len(payload), frame[4], frame[5], frame[6], frame[7])
    return header + payload + frame[10 + length:12 + length]


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    data = bytearray(frame)
    op = rng.randrange(8)
    if op == 0 and data:  # bit flips
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
    elif op == 1:  # truncation
        data = data[: rng.randrange(len(data))]
    elif op == 2:  # garbage
        data = bytearray(rng.randbytes(rng.randrange(1, 80)))
    elif op == 3 and len(data) > 9:  # unknown message id (CRC now wrong too)
        data[7:10] = rng.randbytes(3)
    elif op == 4 and len(data) > 2:  # length field lies
        data[1] = rng.randrange(256)
    elif op == 5:  # MAVLink 1 framing
        data = bytearray(_mavlink1(bytes(data)))
    elif op == 6:  # stray start bytes spliced in
        i = rng.randrange(len(data) + 1)
        data[i:i] = bytes([rng.choice([0xFD, 0xFE])]) * rng.randrange(1, 4)
    # op == 7: leave intact (a CRC-valid weird frame)
    return bytes(data)


def frames(seed: int, sysids: list[int]) -> Iterator[bytes]:
    """Endless stream of hostile frames for vehicles `sysids`, reproducible from `seed`."""
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    while True:
        frame = _valid_frame(rng, mav, sysids)
        yield frame if rng.random() < 0.25 else _mutate(rng, frame)
