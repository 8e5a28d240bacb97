"""Golden bytes, exact decode errors and a seeded fuzz of the wire codec."""

from __future__ import annotations

import random
import struct

import pytest

from mass_fleet.comms import AgentState, AgentStatus, ClockTick, Disc, Gaussian, WireError, WorldTruth
from mass_fleet.comms import wire
from mass_fleet.errors import MassFleetError

STATE = AgentState(
    agent_id=7,
    seq=3,
    tick=42,
    t_s=0.84,
    pos_m=(1.5, -2.0),
    vel_m_s=(0.25, 0.5),
    psi=0.125,
    consensus_error=(0.0625, -0.03125),
    scale=0.4,
    phase=5,
    flags=1,
)
# fmt: off
STATE_HEX = "".join([
    "4d46", "01", "01",         # magic "MF", version 1, type AGENT_STATE
    "0700",                     # agent_id 7 (u16)
    "03000000",                 # seq 3 (u32)
    "2a00000000000000",         # tick 42 (i64)
    "e17a14ae47e1ea3f",         # t_s 0.84
    "000000000000f83f",         # pos x 1.5
    "00000000000000c0",         # pos y -2.0
    "000000000000d03f",         # vel x 0.25
    "000000000000e03f",         # vel y 0.5
    "000000000000c03f",         # psi 0.125
    "000000000000b03f",         # e x 0.0625
    "000000000000a0bf",         # e y -0.03125
    "9a9999999999d93f",         # scale 0.4
    "05", "01",                 # phase 5, flags 1
])
TICK = ClockTick(tick=5, t_s=0.1, released=True, vehicle_time_s=12.5, finished=True)
TICK_HEX = "4d460102" "0500000000000000" "9a9999999999b93f" "01" "0000000000002940" "01"
TRUTH = WorldTruth(t_s=1.5, source_m=(3.0, -4.0), gaussians=(Gaussian(1.0, 2.0, 3.0),), obstacles=(Disc(5.0, 6.0, 0.5),))
TRUTH_HEX = "".join([
    "4d460103",
    "000000000000f83f", "0000000000000840", "00000000000010c0",  # t_s 1.5, centre (3, -4)
    "01", "01",                                                  # 1 gaussian, 1 obstacle
    "000000000000f03f", "0000000000000040", "0000000000000840",  # A 1, sx 2, sy 3
    "0000000000001440", "0000000000001840", "000000000000e03f",  # obstacle (5, 6) r 0.5
])
STATUS = AgentStatus(agent_id=3, phase=2, text="READY")
STATUS_HEX = "4d460104" "0300" "02" "0500" "5245414459"
# fmt: on


@pytest.mark.parametrize(
    ("message", "golden_hex"),
    [(STATE, STATE_HEX), (TICK, TICK_HEX), (TRUTH, TRUTH_HEX), (STATUS, STATUS_HEX)],
    ids=["state", "tick", "truth", "status"],
)
def test_that_each_message_encodes_to_its_golden_bytes_and_back(message: wire.Message, golden_hex: str) -> None:
    # given a message and its pinned encoding
    # when it is encoded and the golden bytes are decoded
    encoded = wire.encode(message)
    decoded = wire.decode(bytes.fromhex(golden_hex))
    # then both directions agree with the pin
    assert encoded.hex() == golden_hex
    assert decoded == message


def test_that_the_state_message_is_92_bytes() -> None:
    # given / when a state is encoded / then it has the documented fixed size
    assert len(wire.encode_state(STATE)) == 92


def test_that_a_truth_with_no_gaussians_or_obstacles_round_trips() -> None:
    # given an empty truth
    truth = WorldTruth(t_s=0.0, source_m=(0.0, 0.0))
    # when encoded and decoded / then it is 30 bytes and equal
    data = wire.encode_truth(truth)
    assert len(data) == 30
    assert wire.decode_truth(data) == truth


def _state_with(offset: int, value: float) -> bytes:
    data = bytearray(bytes.fromhex(STATE_HEX))
    struct.pack_into("<d", data, offset, value)
    return bytes(data)


def _status_with_length(n: int, text: bytes) -> bytes:
    return bytes.fromhex("4d460104" "0300" "02") + struct.pack("<H", n) + text


@pytest.mark.parametrize(
    ("data", "decoder", "reason", "message"),
    [
        (b"", wire.decode, "wrong_length", "message is 0 bytes (a header needs 4)"),
        (bytes.fromhex(STATE_HEX) + bytes(2**20), wire.decode_state, "oversized",
         "message is 1048668 bytes (no message is longer than 1758)"),
        (b"MF\x01", wire.decode, "wrong_length", "message is 3 bytes (a header needs 4)"),
        (b"XY\x01\x01", wire.decode, "bad_magic", "bad magic b'XY' (expected b'MF')"),
        (b"MF\x02\x01", wire.decode, "bad_version", "unknown wire version 2 (this build reads 1)"),
        (b"MF\x01\x09", wire.decode, "unknown_type", "unknown message type 9"),
        (bytes.fromhex(TICK_HEX), wire.decode_state, "wrong_type", "message type is CLOCK_TICK (expected AGENT_STATE)"),
        (bytes.fromhex(STATE_HEX)[:-1], wire.decode, "wrong_length", "AgentState is 91 bytes (expected 92)"),
        (bytes.fromhex(STATE_HEX) + b"\0", wire.decode, "wrong_length", "AgentState is 93 bytes (expected 92)"),
        (_state_with(4 + 14 + 8 * 5, float("nan")), wire.decode, "non_finite", "AgentState.psi is nan (must be finite)"),
        (_state_with(4 + 14 + 8, float("inf")), wire.decode, "non_finite", "AgentState.pos_m[0] is inf (must be finite)"),
        (bytes.fromhex(TICK_HEX)[:-1] + b"\x02", wire.decode, "bad_value", "ClockTick.finished is 2 (expected 0 or 1)"),
        (bytes.fromhex(TICK_HEX)[:20] + b"\x02" + bytes.fromhex(TICK_HEX)[21:], wire.decode, "bad_value",
         "ClockTick.released is 2 (expected 0 or 1)"),
        (bytes.fromhex(TICK_HEX) + b"\0", wire.decode, "wrong_length", "ClockTick is 31 bytes (expected 30)"),
        (b"MF\x01\x03" + b"\0" * 10, wire.decode, "wrong_length", "WorldTruth is 14 bytes (expected at least 30)"),
        (
            b"MF\x01\x03" + struct.pack("<dddBB", 0, 0, 0, 9, 0),
            wire.decode,
            "count_too_large",
            "WorldTruth has 9 gaussians (max 8)",
        ),
        (
            b"MF\x01\x03" + struct.pack("<dddBB", 0, 0, 0, 0, 65),
            wire.decode,
            "count_too_large",
            "WorldTruth has 65 obstacles (max 64)",
        ),
        (bytes.fromhex(TRUTH_HEX)[:-8], wire.decode, "wrong_length", "WorldTruth is 70 bytes (expected 78)"),
        (
            bytes.fromhex(TRUTH_HEX)[:-8] + struct.pack("<d", float("-inf")),
            wire.decode,
            "non_finite",
            "WorldTruth.obstacles[0][2] is -inf (must be finite)",
        ),
        (b"MF\x01\x04\x03\x00", wire.decode, "wrong_length", "AgentStatus is 6 bytes (expected at least 9)"),
        (_status_with_length(201, b"x" * 201), wire.decode, "count_too_large", "AgentStatus text is 201 bytes (max 200)"),
        (_status_with_length(5, b"READ"), wire.decode, "wrong_length", "AgentStatus is 13 bytes (expected 14)"),
        (_status_with_length(2, b"\xc3\x28"), wire.decode, "bad_text", "AgentStatus text is not UTF-8 (byte 0)"),
    ],
)
def test_that_each_decode_error_names_what_is_wrong(
    data: bytes, decoder: object, reason: str, message: str
) -> None:
    # given bad bytes / when decoded / then one WireError with the exact reason and message
    with pytest.raises(WireError) as info:
        decoder(data)  # type: ignore[operator]
    assert info.value.reason == reason
    assert str(info.value) == message


def test_that_wire_errors_are_mass_fleet_value_errors() -> None:
    # given / when / then the error type refines both our root and ValueError
    assert issubclass(WireError, MassFleetError)
    assert issubclass(WireError, ValueError)


@pytest.mark.parametrize(
    ("message", "reason", "text"),
    [
        (AgentStatus(1, 0, "é" * 101), "count_too_large", "status text is 202 bytes of UTF-8 (max 200)"),
        (
            WorldTruth(0.0, (0.0, 0.0), gaussians=(Gaussian(1.0, 1.0, 1.0),) * 9),
            "count_too_large",
            "cannot encode 9 gaussians (max 8)",
        ),
        (
            AgentState(70000, 0, 0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0, (0.0, 0.0)),
            "bad_value",
            "cannot encode agent_id=70000 (must be an integer in [0, 65535])",
        ),
        (
            AgentState(1, 0, 0, 0.0, (float("nan"), 0.0), (0.0, 0.0), 0.0, (0.0, 0.0)),
            "non_finite",
            "cannot encode pos_m[0]=nan (must be a finite number)",
        ),
        (ClockTick(1, float("inf"), True), "non_finite", "cannot encode t_s=inf (must be a finite number)"),
        (ClockTick(1, 0.1, True, float("nan")), "non_finite", "cannot encode vehicle_time_s=nan (must be a finite number)"),
    ],
)
def test_that_unencodable_values_raise_wire_errors(message: wire.Message, reason: str, text: str) -> None:
    # given a value that does not fit the wire / when encoded / then a named WireError
    with pytest.raises(WireError) as info:
        wire.encode(message)
    assert (info.value.reason, str(info.value)) == (reason, text)


def test_that_random_truncated_and_oversized_bytes_raise_only_wire_errors() -> None:
    # given valid messages and a seeded source of garbage
    rng = random.Random(20240607)
    valid = [bytes.fromhex(h) for h in (STATE_HEX, TICK_HEX, TRUTH_HEX, STATUS_HEX)]
    cases: list[bytes] = []
    for good in valid:
        cases += [good[:n] for n in range(len(good))]  # every truncation
        cases += [good + rng.randbytes(rng.randint(1, 40)) for _ in range(50)]  # oversized
        for _ in range(300):  # random byte flips, header kept half the time
            flipped = bytearray(good)
            for _ in range(rng.randint(1, 6)):
                flipped[rng.randrange(4 if rng.random() < 0.5 else 0, len(flipped))] = rng.randrange(256)
            cases.append(bytes(flipped))
    cases += [rng.randbytes(rng.randint(0, 600)) for _ in range(500)]
    cases += [b"MF\x01" + bytes([t]) + rng.randbytes(rng.randint(0, 2000)) for t in (1, 2, 3, 4) for _ in range(50)]
    # when each is decoded
    outcomes = {"ok": 0, "wire_error": 0}
    for data in cases:
        try:
            wire.decode(data)
            outcomes["ok"] += 1
        except WireError:
            outcomes["wire_error"] += 1
    # then nothing but WireError escaped, and both outcomes occurred
    assert outcomes["ok"] + outcomes["wire_error"] == len(cases)
    assert outcomes["wire_error"] > len(cases) // 2
    assert outcomes["ok"] > 0


def _checked_encode(state: AgentState) -> bytes:
    """encode_state with its one-pack fast path refused, i.e. every value checked one by one."""
    fast = wire._encode_state_fast
    wire._encode_state_fast = lambda _s: None  # type: ignore[assignment]
    try:
        return wire.encode_state(state)
    finally:
        wire._encode_state_fast = fast  # type: ignore[assignment]


def _checked_decode(data: bytes) -> AgentState:
    buf = wire._bounded(data)
    wire._expect_type(buf, wire.MessageType.AGENT_STATE)
    return wire._decode_state_body(buf)


@pytest.mark.parametrize("state", [
    AgentState(7, 2**32 - 1, 2**63 - 1, 1e300, (1e300, 1e300), (-1e300, 0.0), -2.5, (0.0, 1e-300), 0.5, 255, 255),
    AgentState(1, 0, -(2**63), 0.0, (0.0, -0.0), (3.0, 4.0), 40.0, (0.01, -0.02), 1.0, 0, 0),
    AgentState(65535, 3, -1, 0.01, (2, 3), (1, 1), 5, (0, 0), 1),  # ints where floats go
])
def test_that_the_state_fast_paths_give_exactly_what_the_checked_paths_give(state: AgentState) -> None:
    # (the first state's floats sum to infinity: the fast encoder hands it to the checked one)
    data = wire.encode_state(state)
    assert data == _checked_encode(state)
    assert wire.decode_state(data) == _checked_decode(data) == state


@pytest.mark.parametrize("state, reason", [
    (AgentState(True, 0, 0, 0.0, (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0)), "bad_value"),  # a bool is no agent id
    (AgentState(1, -1, 0, 0.0, (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0)), "bad_value"),
    (AgentState(1, 0, 0, float("nan"), (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0)), "non_finite"),
    (AgentState(1, 0, 0, 0.0, (0.0, float("inf")), (0.0, 0.0), 1.0, (0.0, 0.0)), "non_finite"),
    (AgentState(1, 0, 0, 0.0, (0.0,), (0.0, 0.0), 1.0, (0.0, 0.0)), "bad_value"),  # type: ignore[arg-type]
    (AgentState(1, 0, 0, "0", (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0)), None),  # type: ignore[arg-type]
])
def test_that_a_state_the_fast_encoder_declines_is_judged_by_the_checked_one(state: AgentState, reason: str | None) -> None:
    if reason is None:  # float("0") is a number to both paths
        assert wire.encode_state(state) == _checked_encode(state)
        return
    with pytest.raises(WireError) as caught:
        wire.encode_state(state)
    assert caught.value.reason == reason


def test_that_a_non_finite_state_on_the_wire_is_refused_by_the_fast_decoder_too() -> None:
    good = wire.encode_state(AgentState(1, 0, 0, 0.0, (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0)))
    for index in range(9):  # each float in turn
        offset = 4 + struct.calcsize("<HIq") + 8 * index
        bad = good[:offset] + struct.pack("<d", float("nan")) + good[offset + 8:]
        with pytest.raises(WireError) as caught:
            wire.decode_state(bad)
        assert caught.value.reason == "non_finite"
