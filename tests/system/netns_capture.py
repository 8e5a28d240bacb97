"""Capture a namespace host's ``eth0`` with a raw ``AF_PACKET`` socket, and search the TCP it carried.

There is no tcpdump on the test machine, and none is needed: run as a script inside the host
(``ip netns exec NS python netns_capture.py eth0 OUT.pcap``) it binds one ``SOCK_RAW`` socket of
protocol ``ETH_P_ALL`` to the interface (frames in both directions), prints ``capturing on eth0``,
writes every frame to a classic pcap file until SIGTERM, and prints ``captured N frames, dropped D``
(the kernel's ``PACKET_STATISTICS``: frames lost because the socket's buffer was full).

The rest is for the test: :func:`read_pcap` reads the file back, :func:`tcp_streams` reassembles
each TCP direction's payload in sequence order (so a string split across segments is still
found), and :func:`count` counts a byte string in them.
"""

from __future__ import annotations

import signal
import socket
import struct
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

ETH_P_ALL = 0x0003
SOL_PACKET = 263
PACKET_STATISTICS = 6
SO_RCVBUFFORCE = 33
RECEIVE_BUFFER_BYTES = 32 << 20
"""Root may force a socket buffer past rmem_max: enough for seconds of the fleet's traffic."""
SNAPLEN = 262_144
"""veth hands over offloaded (GSO) frames bigger than the MTU; keep them whole."""
_PCAP_HEADER = struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, SNAPLEN, 1)  # LINKTYPE_ETHERNET


@dataclass(frozen=True)
class Segment:
    """One TCP segment with payload: its direction (src, sport, dst, dport), sequence number and bytes."""

    flow: tuple[str, int, str, int]
    seq: int
    payload: bytes


def capture(interface: str, out: Path) -> int:
    """Write every frame on ``interface`` to ``out`` until SIGTERM or SIGINT; returns 0."""
    stop = False

    def request_stop(_signum: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RECEIVE_BUFFER_BYTES)
    sock.bind((interface, 0))
    sock.settimeout(0.2)  # to notice the stop request; frames wait in the socket's buffer meanwhile
    frames = 0
    with open(out, "wb") as pcap:
        pcap.write(_PCAP_HEADER)
        print(f"capturing on {interface}", flush=True)
        while not stop:
            try:
                frame = sock.recv(SNAPLEN)
            except TimeoutError:
                continue
            now = time.time()
            pcap.write(struct.pack("<IIII", int(now), int((now % 1) * 1e6), len(frame), len(frame)) + frame)
            frames += 1
    _packets, dropped = struct.unpack("II", sock.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))
    sock.close()
    print(f"captured {frames} frames, dropped {dropped}", flush=True)
    return 0


def read_pcap(path: Path) -> list[bytes]:
    """The frames of a pcap file written by :func:`capture`."""
    data = path.read_bytes()
    if data[:24] != _PCAP_HEADER:
        raise ValueError(f"{path} is not a pcap file of this module")
    frames, offset = [], 24
    while offset + 16 <= len(data):
        _sec, _usec, caplen, _length = struct.unpack_from("<IIII", data, offset)
        frames.append(data[offset + 16:offset + 16 + caplen])
        offset += 16 + caplen
    return frames


def tcp_segments(frames: Iterable[bytes]) -> list[Segment]:
    """The IPv4 TCP segments that carry payload (Ethernet II frames; anything else is skipped)."""
    segments = []
    for frame in frames:
        if len(frame) < 34 or frame[12:14] != b"\x08\x00" or frame[23] != 6:
            continue
        ihl = (frame[14] & 0x0F) * 4
        total = struct.unpack_from("!H", frame, 16)[0]
        tcp = 14 + ihl
        src, dst = socket.inet_ntoa(frame[26:30]), socket.inet_ntoa(frame[30:34])
        sport, dport, seq = struct.unpack_from("!HHI", frame, tcp)
        offset = tcp + (frame[tcp + 12] >> 4) * 4
        # an offloaded frame may carry IP total length 0 (TSO): then its payload runs to the frame's end
        end = 14 + total if total else len(frame)
        if end > offset:
            segments.append(Segment((src, sport, dst, dport), seq, frame[offset:end]))
    return segments


def tcp_streams(segments: Iterable[Segment]) -> dict[tuple[str, int, str, int], bytes]:
    """Each direction's payload in sequence order, each byte once (retransmissions are dropped)."""
    by_flow: dict[tuple[str, int, str, int], list[Segment]] = {}
    for segment in segments:
        by_flow.setdefault(segment.flow, []).append(segment)
    streams = {}
    for flow, parts in by_flow.items():
        first = parts[0].seq
        ordered = sorted(parts, key=lambda s: (s.seq - first) % (1 << 32))
        out, covered = bytearray(), 0
        for segment in ordered:
            start = (segment.seq - first) % (1 << 32)
            end = start + len(segment.payload)
            if end > covered:
                out += segment.payload[max(0, covered - start):]
                covered = end
        streams[flow] = bytes(out)
    return streams


def count(streams: Iterable[bytes], needle: bytes) -> int:
    """How often ``needle`` occurs in all of ``streams`` together."""
    return sum(stream.count(needle) for stream in streams)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: netns_capture.py INTERFACE OUT.pcap")
    sys.exit(capture(sys.argv[1], Path(sys.argv[2])))
