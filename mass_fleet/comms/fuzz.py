"""Seeded generator of hostile bus payloads: mutations of real encoded messages, and random bytes.

Pure (bytes in, bytes out, no network). Show it the real messages seen on the fleet's keys with
:meth:`HostileGenerator.observe`; each :meth:`~HostileGenerator.draw` then returns a
:class:`Hostile` payload for one target key, labelled with its class (:data:`KINDS`) and with the
reason a receiving endpoint counts it under (:func:`receiver_reason`).

It never returns a payload an endpoint would accept. A mutation that still decodes as a valid,
newer message for its key (a flipped mantissa bit of the newest state, a bit flip that moves a
tick forward) is a forgery that no receiver can tell from the real sender without
authentication: it is drawn again and counted in ``skipped``. What it sends is therefore exactly
the malformed, mislabelled and replayed traffic receivers must count and drop.

"Newer" is judged against what a receiver has for certain, not against the newest real message
the generator saw: a receiver may not have that one yet when a payload reaches it (a router
forwards the real message and ours on different threads, and ours can overtake it). So a valid
mutation is sent only if it is no newer than the real message ``receiver_lag`` before the newest,
or is a real message byte for byte (a replay: whichever copy a receiver takes first, it drops
the other as stale, and both say the same). A bit flip in the newest state's seq, or in its
position with the seq kept, is drawn again.
"""

from __future__ import annotations

import math
import random
import struct
from collections import Counter, deque
from dataclasses import dataclass
from typing import Literal

from mass_fleet.comms import wire
from mass_fleet.comms.errors import WireError
from mass_fleet.comms.messages import AgentState, AgentStatus, ClockTick, Message, WorldTruth

Target = Literal["state", "truth", "tick", "status"]
"""Which key a payload goes to: the target agent's state or status, the world truth, the clock tick."""

KINDS = ("random_bytes", "bit_flip", "truncated", "extended", "oversized", "bad_magic", "bad_version",
         "unknown_type", "wrong_type", "non_finite", "absurd_count", "id_spoof", "replay")
_KINDS_OF: dict[Target, tuple[str, ...]] = {
    "state": tuple(k for k in KINDS if k != "absurd_count"),
    "truth": tuple(k for k in KINDS if k != "id_spoof"),
    "tick": tuple(k for k in KINDS if k not in ("absurd_count", "id_spoof")),
    "status": tuple(k for k in KINDS if k not in ("non_finite", "replay")),  # a supervisor keeps any valid status
}
_TYPE_OF: dict[Target, wire.MessageType] = {
    "state": wire.MessageType.AGENT_STATE, "truth": wire.MessageType.WORLD_TRUTH,
    "tick": wire.MessageType.CLOCK_TICK, "status": wire.MessageType.AGENT_STATUS,
}
_DECODE = {"state": wire.decode_state, "truth": wire.decode_truth, "tick": wire.decode_tick,
           "status": wire.decode_status}
_STATE_FLOATS = tuple(18 + 8 * i for i in range(9))
_TICK_FLOATS = (12, 21)
_POOL = 64
"""Real messages kept per target to mutate (the newest ones)."""


@dataclass(frozen=True, slots=True)
class Hostile:
    """One payload to publish on ``target``'s key, and what a receiver must count it as."""

    target: Target
    kind: str
    payload: bytes
    reason: str


def receiver_reason(target: Target, payload: bytes, agent_id: int, newest: Message | None) -> str | None:
    """The drop reason an endpoint counts ``payload`` under on ``target``'s key (of ``agent_id`` for
    state and status), given the newest real message there; None if it would be accepted."""
    try:
        message = _DECODE[target](payload)
    except WireError as exc:
        return exc.reason
    if isinstance(message, (AgentState, AgentStatus)) and message.agent_id != agent_id:
        return "id_mismatch"
    if newest is not None and _order(message) <= _order(newest) and target != "status":
        return "stale"
    return None


def _order(message: Message) -> tuple[float, ...]:
    """The ordering an endpoint keeps the newest by (see ``endpoints.py``)."""
    if isinstance(message, AgentState):
        return (message.tick, message.seq)
    if isinstance(message, ClockTick):
        return (message.tick, message.released)
    if isinstance(message, WorldTruth):
        return (message.t_s,)
    return ()


class HostileGenerator:
    """Draws hostile payloads for ``targets``, reproducibly from ``seed``.

    ``agent_id`` is the agent whose state (and status) key is attacked. Roughly
    ``oversized_share`` of the payloads are oversized (``MAX_MESSAGE_BYTES`` + 1 up to
    ``max_oversized_bytes``, log-uniform), the rest spread evenly over the target's classes.
    """

    def __init__(self, seed: int, agent_id: int, targets: tuple[Target, ...] = ("state", "truth", "tick"), *,
                 oversized_share: float = 0.002, max_oversized_bytes: int = 2**20, receiver_lag: int = 1) -> None:
        self.rng = random.Random(seed)
        self.agent_id = agent_id
        self.targets = targets
        if receiver_lag < 0 or receiver_lag >= _POOL:
            raise ValueError(f"receiver_lag must be 0 to {_POOL - 1}, not {receiver_lag}")
        self.receiver_lag = receiver_lag
        """How many of the newest real messages on a key a receiver may not have yet when a payload
        reaches it (module docstring). One in a lockstep fleet: an agent publishes its tick-k state
        only after every neighbour's tick k-1 state was taken in."""
        self.oversized_share = oversized_share
        self.max_oversized_bytes = max_oversized_bytes
        self._pool: dict[Target, deque[bytes]] = {t: deque(maxlen=_POOL) for t in _TYPE_OF}
        self._newest: dict[Target, Message] = {}
        self._other_ids: set[int] = set()
        self.skipped: Counter[str] = Counter()
        """Mutations drawn again because a receiver would have accepted them, by class."""
        self._pool["status"].append(wire.encode_status(AgentStatus(agent_id, 3, "RUN")))

    # ------------------------------------------------------------ real traffic

    def observe(self, target: Target, payload: bytes, key_agent_id: int | None = None) -> None:
        """A message seen on ``target``'s key (for states and statuses, of agent ``key_agent_id``).

        Kept only if a receiver would accept it (of the right type and id, newer than the newest):
        so our own payloads, echoed back by the network, never become material. States of other
        agents only lend their ids to the id spoofs.
        """
        try:
            message = _DECODE[target](payload)
        except WireError:
            return
        if isinstance(message, (AgentState, AgentStatus)):
            if key_agent_id is not None and message.agent_id != key_agent_id:
                return
            if message.agent_id != self.agent_id:
                self._other_ids.add(message.agent_id)
                return
        if receiver_reason(target, payload, self.agent_id, self._newest.get(target)) is not None:
            return
        self._pool[target].append(bytes(payload))
        self._newest[target] = message

    def ready(self) -> bool:
        """Every target has a real message to mutate."""
        return all(self._pool[t] for t in self.targets)

    # ------------------------------------------------------------ drawing

    def draw(self) -> Hostile:
        """The next hostile payload (raises RuntimeError before :meth:`ready`)."""
        if not self.ready():
            raise RuntimeError(f"no real message observed yet for {[t for t in self.targets if not self._pool[t]]}")
        rng = self.rng
        target = rng.choice(self.targets)
        kind = "oversized" if rng.random() < self.oversized_share else rng.choice(
            [k for k in _KINDS_OF[target] if k != "oversized"])
        for _ in range(1000):
            payload = self._mutate(target, kind)
            reason = receiver_reason(target, payload, self.agent_id, self._newest.get(target))
            if reason is not None and (reason != "stale" or self._stale_for_every_receiver(target, payload)):
                return Hostile(target, kind, payload, reason)
            self.skipped[kind] += 1
        raise RuntimeError(f"no {kind} payload for {target} that a receiver would drop")  # pragma: no cover

    def _stale_for_every_receiver(self, target: Target, payload: bytes) -> bool:
        """Whether a receiver up to ``receiver_lag`` real messages behind drops ``payload`` (valid,
        and stale against the newest) as stale too, or takes the same message as the real one."""
        pool = self._pool[target]
        if payload in pool:
            return True
        if len(pool) <= self.receiver_lag:
            return False
        return receiver_reason(target, payload, self.agent_id, _DECODE[target](pool[-1 - self.receiver_lag])) == "stale"

    def _mutate(self, target: Target, kind: str) -> bytes:
        rng = self.rng
        src = rng.choice(self._pool[target])
        if kind == "random_bytes":
            if rng.random() < 0.5:
                return rng.randbytes(rng.randrange(0, 120))
            return wire.MAGIC + bytes([wire.WIRE_VERSION, rng.randint(1, 4)]) + rng.randbytes(rng.randrange(0, 200))
        if kind == "bit_flip":
            data = bytearray(src)
            for _ in range(rng.randint(1, 4)):
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            return bytes(data)
        if kind == "truncated":
            return src[: rng.randrange(len(src))]
        if kind == "extended":
            return src + rng.randbytes(rng.randint(1, 64))
        if kind == "oversized":
            lo, hi = math.log(wire.MAX_MESSAGE_BYTES + 1), math.log(self.max_oversized_bytes)
            size = int(math.exp(rng.uniform(lo, hi)))
            return src + rng.randbytes(size - len(src))
        if kind == "bad_magic":
            magic = rng.randbytes(2)
            return (magic if magic != wire.MAGIC else b"FM") + src[2:]
        if kind == "bad_version":
            return src[:2] + bytes([rng.choice([v for v in range(256) if v != wire.WIRE_VERSION])]) + src[3:]
        if kind == "unknown_type":
            known = {int(t) for t in wire.MessageType}
            return src[:3] + bytes([rng.choice([t for t in range(256) if t not in known])]) + src[4:]
        if kind == "wrong_type":
            others = [t for t in _TYPE_OF if t != target and self._pool[t]]
            return rng.choice(self._pool[rng.choice(others)])
        if kind == "non_finite":
            return self._non_finite(target, src)
        if kind == "absurd_count":
            if target == "truth":
                field, limit = rng.choice([(0, wire.MAX_GAUSSIANS), (1, wire.MAX_OBSTACLES)])
                return src[: 28 + field] + bytes([rng.randint(limit + 1, 255)]) + src[29 + field:]
            return src[:7] + struct.pack("<H", rng.randint(wire.MAX_STATUS_TEXT_BYTES + 1, 0xFFFF)) + src[9:]
        if kind == "id_spoof":
            ids = sorted(self._other_ids) or [0]
            fake = rng.choice(ids) if rng.random() < 0.7 else rng.randrange(0x10000)
            fake = fake if fake != self.agent_id else (fake + 1) & 0xFFFF
            return src[:4] + struct.pack("<H", fake) + src[6:]
        if kind == "replay":
            return src
        raise ValueError(f"unknown hostile payload class {kind!r}")

    def _non_finite(self, target: Target, src: bytes) -> bytes:
        rng = self.rng
        if target == "state":
            offsets: tuple[int, ...] = _STATE_FLOATS
        elif target == "tick":
            offsets = _TICK_FLOATS
        else:
            offsets = tuple(4 + 8 * i for i in range(3)) + tuple(range(30, len(src) - 7, 8))
        data = bytearray(src)
        struct.pack_into("<d", data, rng.choice(offsets), rng.choice([math.nan, math.inf, -math.inf]))
        return bytes(data)
