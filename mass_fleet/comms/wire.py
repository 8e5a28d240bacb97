"""Compact, versioned binary encoding of the bus messages (pure functions, no I/O).

Every message is a 4-byte header followed by a body, all little-endian:

=======  =====  ===========================================================
offset   type   field
=======  =====  ===========================================================
0        2s     magic ``b"MF"``
2        u8     wire version (:data:`WIRE_VERSION`)
3        u8     message type (:class:`MessageType`)
=======  =====  ===========================================================

Bodies (``struct`` formats, after the header):

- ``AGENT_STATE`` (88 bytes) ``<HIq9dBB``: agent_id u16, seq u32, tick i64, t_s, pos x/y,
  vel x/y, psi, consensus_error x/y, scale (f64 each), phase u8, flags u8.
- ``CLOCK_TICK`` (26 bytes after the header) ``<qdBdB``: tick i64, t_s f64, released u8 (0 or 1), vehicle_time_s
  f64, finished u8 (0 or 1).
- ``WORLD_TRUTH`` (26 + 24·(n_g + n_o) bytes) ``<dddBB`` then n_g × ``<ddd`` gaussians
  (amplitude, sigma_x_m, sigma_y_m) then n_o × ``<ddd`` obstacles (x, y, radius_m).
- ``AGENT_STATUS`` (5 + n bytes) ``<HBH``: agent_id u16, phase u8, text length u16, then n bytes
  of UTF-8 text (n ≤ :data:`MAX_STATUS_TEXT_BYTES`).

The length of every message is fully determined by its header and counts; anything else is a
:class:`WireError`. All floats must be finite. A receiver can therefore drop garbage by catching
one exception type and counting ``WireError.reason``. Input longer than the longest message
(:data:`MAX_MESSAGE_BYTES`) is refused as ``oversized`` before it is copied or parsed.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from enum import IntEnum

from mass_fleet.comms.errors import WireError
from mass_fleet.comms.messages import (
    AgentState,
    AgentStatus,
    ClockTick,
    Disc,
    Gaussian,
    Message,
    WorldTruth,
)

MAGIC = b"MF"
WIRE_VERSION = 1
MAX_GAUSSIANS = 8
MAX_OBSTACLES = 64
MAX_STATUS_TEXT_BYTES = 200


class MessageType(IntEnum):
    """The message-type byte of the header."""

    AGENT_STATE = 1
    CLOCK_TICK = 2
    WORLD_TRUTH = 3
    AGENT_STATUS = 4


_HEADER = struct.Struct("<2sBB")
_STATE = struct.Struct("<HIq9dBB")
_TICK = struct.Struct("<qdBdB")
_TRUTH = struct.Struct("<dddBB")
_TRIPLE = struct.Struct("<ddd")
_STATUS = struct.Struct("<HBH")
_STATE_MESSAGE = struct.Struct("<2sBBHIq9dBB")
"""Header and state body in one (the fast paths of encode_state and decode_state)."""

MAX_MESSAGE_BYTES = _HEADER.size + _TRUTH.size + _TRIPLE.size * (MAX_GAUSSIANS + MAX_OBSTACLES)
"""1758: a truth with every gaussian and obstacle; nothing valid is longer."""

_U8 = (0, 0xFF)
_U16 = (0, 0xFFFF)
_U32 = (0, 0xFFFF_FFFF)
_I64 = (-(2**63), 2**63 - 1)


# ---------------------------------------------------------------- encoding


def encode(message: Message) -> bytes:
    """Encode any bus message; raises :class:`WireError` for values that do not fit the wire."""
    if isinstance(message, AgentState):
        return encode_state(message)
    if isinstance(message, ClockTick):
        return encode_tick(message)
    if isinstance(message, WorldTruth):
        return encode_truth(message)
    if isinstance(message, AgentStatus):
        return encode_status(message)
    raise WireError("wrong_type", f"cannot encode {type(message).__name__}")


def encode_state(state: AgentState) -> bytes:
    """Encode an :class:`AgentState` into 92 bytes."""
    fast = _encode_state_fast(state)
    if fast is not None:
        return fast
    floats = (
        _num(state.t_s, "t_s"),
        *_pair(state.pos_m, "pos_m"),
        *_pair(state.vel_m_s, "vel_m_s"),
        _num(state.psi, "psi"),
        *_pair(state.consensus_error, "consensus_error"),
        _num(state.scale, "scale"),
    )
    _check_finite_out(floats, _STATE_FLOAT_NAMES)
    return _header(MessageType.AGENT_STATE) + _STATE.pack(
        _int_in(state.agent_id, _U16, "agent_id"),
        _int_in(state.seq, _U32, "seq"),
        _int_in(state.tick, _I64, "tick"),
        *floats,
        _int_in(state.phase, _U8, "phase"),
        _int_in(state.flags, _U8, "flags"),
    )


def _encode_state_fast(state: AgentState) -> bytes | None:
    """The common case in one ``pack``: exact ints in range and finite floats; None sends every
    other state to the checking path (which names what is wrong). A companion encodes one state a
    tick, and the checks cost more than the packing."""
    agent_id, seq, tick, phase, flags = state.agent_id, state.seq, state.tick, state.phase, state.flags
    if not (type(agent_id) is int and type(seq) is int and type(tick) is int and type(phase) is int
            and type(flags) is int and 0 <= agent_id <= 0xFFFF and 0 <= seq <= 0xFFFF_FFFF
            and _I64[0] <= tick <= _I64[1] and 0 <= phase <= 0xFF and 0 <= flags <= 0xFF):
        return None
    try:
        (px, py), (vx, vy), (ex, ey) = state.pos_m, state.vel_m_s, state.consensus_error
        floats = (float(state.t_s), float(px), float(py), float(vx), float(vy), float(state.psi), float(ex), float(ey),
                  float(state.scale))
    except (TypeError, ValueError):
        return None
    if not math.isfinite(sum(floats)):  # a sum that overflows takes the checking path, which accepts it
        return None
    return _STATE_MESSAGE.pack(MAGIC, WIRE_VERSION, MessageType.AGENT_STATE, agent_id, seq, tick, *floats, phase, flags)


def encode_tick(tick: ClockTick) -> bytes:
    """Encode a :class:`ClockTick` into 30 bytes."""
    t_s = _num(tick.t_s, "t_s")
    vehicle_time_s = _num(tick.vehicle_time_s, "vehicle_time_s")
    _check_finite_out((t_s, vehicle_time_s), ("t_s", "vehicle_time_s"))  # what the decoder refuses
    return _header(MessageType.CLOCK_TICK) + _TICK.pack(
        _int_in(tick.tick, _I64, "tick"), t_s, 1 if tick.released else 0, vehicle_time_s, 1 if tick.finished else 0
    )


def encode_truth(truth: WorldTruth) -> bytes:
    """Encode a :class:`WorldTruth`; at most 8 gaussians and 64 obstacles."""
    gaussians = [_triple(g, f"gaussians[{i}]") for i, g in enumerate(truth.gaussians)]
    obstacles = [_triple(o, f"obstacles[{i}]") for i, o in enumerate(truth.obstacles)]
    _check_count(len(gaussians), MAX_GAUSSIANS, "gaussians")
    _check_count(len(obstacles), MAX_OBSTACLES, "obstacles")
    cx, cy = _pair(truth.source_m, "source_m")
    t_s = _num(truth.t_s, "t_s")
    _check_finite_out((t_s, cx, cy), ("t_s", "source_m[0]", "source_m[1]"))
    parts = [_header(MessageType.WORLD_TRUTH), _TRUTH.pack(t_s, cx, cy, len(gaussians), len(obstacles))]
    for name, triples in (("gaussians", gaussians), ("obstacles", obstacles)):
        for i, t in enumerate(triples):
            _check_finite_out(t, tuple(f"{name}[{i}][{k}]" for k in range(3)))
            parts.append(_TRIPLE.pack(*t))
    return b"".join(parts)


def encode_status(status: AgentStatus) -> bytes:
    """Encode an :class:`AgentStatus`; the text must be at most 200 bytes of UTF-8."""
    text = status.text.encode("utf-8")
    if len(text) > MAX_STATUS_TEXT_BYTES:
        raise WireError(
            "count_too_large",
            f"status text is {len(text)} bytes of UTF-8 (max {MAX_STATUS_TEXT_BYTES})",
        )
    return (
        _header(MessageType.AGENT_STATUS)
        + _STATUS.pack(_int_in(status.agent_id, _U16, "agent_id"), _int_in(status.phase, _U8, "phase"), len(text))
        + text
    )


# ---------------------------------------------------------------- decoding


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Decode any bus message; raises :class:`WireError` (and nothing else) on bad input."""
    buf = _bounded(data)
    kind = _read_header(buf)
    if kind == MessageType.AGENT_STATE:
        return _decode_state_body(buf)
    if kind == MessageType.CLOCK_TICK:
        return _decode_tick_body(buf)
    if kind == MessageType.WORLD_TRUTH:
        return _decode_truth_body(buf)
    return _decode_status_body(buf)


def decode_state(data: bytes | bytearray | memoryview) -> AgentState:
    """Decode bytes that must be an :class:`AgentState`."""
    if len(data) == _STATE_MESSAGE.size:  # the common case in one unpack; anything odd takes the checking path
        magic, version, kind, agent_id, seq, tick, t_s, px, py, vx, vy, psi, ex, ey, scale, phase, flags = \
            _STATE_MESSAGE.unpack(data)
        if magic == MAGIC and version == WIRE_VERSION and kind == MessageType.AGENT_STATE \
                and math.isfinite(t_s + px + py + vx + vy + psi + ex + ey + scale):
            return AgentState(agent_id=agent_id, seq=seq, tick=tick, t_s=t_s, pos_m=(px, py), vel_m_s=(vx, vy), psi=psi,
                              consensus_error=(ex, ey), scale=scale, phase=phase, flags=flags)
    buf = _bounded(data)
    _expect_type(buf, MessageType.AGENT_STATE)
    return _decode_state_body(buf)


def decode_tick(data: bytes | bytearray | memoryview) -> ClockTick:
    """Decode bytes that must be a :class:`ClockTick`."""
    buf = _bounded(data)
    _expect_type(buf, MessageType.CLOCK_TICK)
    return _decode_tick_body(buf)


def decode_truth(data: bytes | bytearray | memoryview) -> WorldTruth:
    """Decode bytes that must be a :class:`WorldTruth`."""
    buf = _bounded(data)
    _expect_type(buf, MessageType.WORLD_TRUTH)
    return _decode_truth_body(buf)


def decode_status(data: bytes | bytearray | memoryview) -> AgentStatus:
    """Decode bytes that must be an :class:`AgentStatus`."""
    buf = _bounded(data)
    _expect_type(buf, MessageType.AGENT_STATUS)
    return _decode_status_body(buf)


_STATE_FLOAT_NAMES = (
    "t_s",
    "pos_m[0]",
    "pos_m[1]",
    "vel_m_s[0]",
    "vel_m_s[1]",
    "psi",
    "consensus_error[0]",
    "consensus_error[1]",
    "scale",
)


def _decode_state_body(buf: bytes) -> AgentState:
    _expect_length(buf, _HEADER.size + _STATE.size, "AgentState")
    agent_id, seq, tick, *floats, phase, flags = _STATE.unpack_from(buf, _HEADER.size)
    _check_finite_in(floats, _STATE_FLOAT_NAMES, "AgentState")
    t_s, px, py, vx, vy, psi, ex, ey, scale = floats
    return AgentState(
        agent_id=agent_id,
        seq=seq,
        tick=tick,
        t_s=t_s,
        pos_m=(px, py),
        vel_m_s=(vx, vy),
        psi=psi,
        consensus_error=(ex, ey),
        scale=scale,
        phase=phase,
        flags=flags,
    )


def _decode_tick_body(buf: bytes) -> ClockTick:
    _expect_length(buf, _HEADER.size + _TICK.size, "ClockTick")
    tick, t_s, released, vehicle_time_s, finished = _TICK.unpack_from(buf, _HEADER.size)
    _check_finite_in((t_s, vehicle_time_s), ("t_s", "vehicle_time_s"), "ClockTick")
    for name, flag in (("released", released), ("finished", finished)):
        if flag not in (0, 1):
            raise WireError("bad_value", f"ClockTick.{name} is {flag} (expected 0 or 1)")
    return ClockTick(tick=tick, t_s=t_s, released=bool(released), vehicle_time_s=vehicle_time_s, finished=bool(finished))


def _decode_truth_body(buf: bytes) -> WorldTruth:
    fixed = _HEADER.size + _TRUTH.size
    if len(buf) < fixed:
        raise WireError("wrong_length", f"WorldTruth is {len(buf)} bytes (expected at least {fixed})")
    t_s, cx, cy, n_g, n_o = _TRUTH.unpack_from(buf, _HEADER.size)
    if n_g > MAX_GAUSSIANS:
        raise WireError("count_too_large", f"WorldTruth has {n_g} gaussians (max {MAX_GAUSSIANS})")
    if n_o > MAX_OBSTACLES:
        raise WireError("count_too_large", f"WorldTruth has {n_o} obstacles (max {MAX_OBSTACLES})")
    _expect_length(buf, fixed + _TRIPLE.size * (n_g + n_o), "WorldTruth")
    _check_finite_in((t_s, cx, cy), ("t_s", "source_m[0]", "source_m[1]"), "WorldTruth")
    triples = [_TRIPLE.unpack_from(buf, fixed + _TRIPLE.size * i) for i in range(n_g + n_o)]
    for i, t in enumerate(triples):
        name = f"gaussians[{i}]" if i < n_g else f"obstacles[{i - n_g}]"
        _check_finite_in(t, tuple(f"{name}[{k}]" for k in range(3)), "WorldTruth")
    return WorldTruth(
        t_s=t_s,
        source_m=(cx, cy),
        gaussians=tuple(Gaussian(*t) for t in triples[:n_g]),
        obstacles=tuple(Disc(*t) for t in triples[n_g:]),
    )


def _decode_status_body(buf: bytes) -> AgentStatus:
    fixed = _HEADER.size + _STATUS.size
    if len(buf) < fixed:
        raise WireError("wrong_length", f"AgentStatus is {len(buf)} bytes (expected at least {fixed})")
    agent_id, phase, n = _STATUS.unpack_from(buf, _HEADER.size)
    if n > MAX_STATUS_TEXT_BYTES:
        raise WireError("count_too_large", f"AgentStatus text is {n} bytes (max {MAX_STATUS_TEXT_BYTES})")
    _expect_length(buf, fixed + n, "AgentStatus")
    try:
        text = buf[fixed:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError("bad_text", f"AgentStatus text is not UTF-8 (byte {exc.start})") from None
    return AgentStatus(agent_id=agent_id, phase=phase, text=text)


# ---------------------------------------------------------------- helpers


def _bounded(data: bytes | bytearray | memoryview) -> bytes:
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError("oversized", f"message is {len(data)} bytes (no message is longer than {MAX_MESSAGE_BYTES})")
    return bytes(data)


def _header(kind: MessageType) -> bytes:
    return _HEADER.pack(MAGIC, WIRE_VERSION, kind)


def _read_header(buf: bytes) -> MessageType:
    if len(buf) < _HEADER.size:
        raise WireError("wrong_length", f"message is {len(buf)} bytes (a header needs {_HEADER.size})")
    magic, version, kind = _HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise WireError("bad_magic", f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != WIRE_VERSION:
        raise WireError("bad_version", f"unknown wire version {version} (this build reads {WIRE_VERSION})")
    try:
        return MessageType(kind)
    except ValueError:
        raise WireError("unknown_type", f"unknown message type {kind}") from None


def _expect_type(buf: bytes, expected: MessageType) -> None:
    kind = _read_header(buf)
    if kind != expected:
        raise WireError("wrong_type", f"message type is {kind.name} (expected {expected.name})")


def _expect_length(buf: bytes, expected: int, what: str) -> None:
    if len(buf) != expected:
        raise WireError("wrong_length", f"{what} is {len(buf)} bytes (expected {expected})")


def _check_finite_in(values: Iterable[float], names: Sequence[str], what: str) -> None:
    for value, name in zip(values, names, strict=True):
        if not math.isfinite(value):
            raise WireError("non_finite", f"{what}.{name} is {value} (must be finite)")


def _check_finite_out(values: Iterable[float], names: Sequence[str]) -> None:
    for value, name in zip(values, names, strict=True):
        if not math.isfinite(_num(value, name)):
            raise WireError("non_finite", f"cannot encode {name}={value!r} (must be a finite number)")


def _num(value: object, name: str) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise WireError("bad_value", f"cannot encode {name}={value!r} (not a number)") from None


def _check_count(count: int, limit: int, name: str) -> None:
    if count > limit:
        raise WireError("count_too_large", f"cannot encode {count} {name} (max {limit})")


def _int_in(value: int, bounds: tuple[int, int], name: str) -> int:
    lo, hi = bounds
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise WireError("bad_value", f"cannot encode {name}={value!r} (must be an integer in [{lo}, {hi}])")
    return value


def _pair(value: Sequence[float], name: str) -> tuple[float, float]:
    if len(value) != 2:
        raise WireError("bad_value", f"cannot encode {name}: expected 2 components, got {len(value)}")
    return _num(value[0], f"{name}[0]"), _num(value[1], f"{name}[1]")


def _triple(value: Sequence[float], name: str) -> tuple[float, float, float]:
    if len(value) != 3:
        raise WireError("bad_value", f"cannot encode {name}: expected 3 components, got {len(value)}")
    return tuple(_num(v, f"{name}[{k}]") for k, v in enumerate(value))  # type: ignore[return-value]
