"""Stateless MAVLink services: parameters, PING, TIMESYNC, MAVFTP refusal, empty mission.

Pure functions from a request to its reply messages, kept out of autopilot.py because none
of them depends on the flight state.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sim_vehicles.params import ParamTable, decode_param_id

FTP_OPCODE_NAK = 129
FTP_OPEN_FILE_RO = 4
FTP_ERR_FILE_NOT_FOUND = 10
FTP_ERR_UNKNOWN_COMMAND = 9


def statustext(text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> Any:
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0)


def param_value(params: ParamTable, name: str) -> Any:
    wire, wire_type = params.encode(name)
    return mavlink.MAVLink_param_value_message(name.encode("ascii"), wire, wire_type,
                                               len(params), params.index_of(name))


def param_request(params: ParamTable, msg: Any) -> tuple[list[Any], list[Any]]:
    """(replies to the origin link, messages for every link) for a PARAM_* request."""
    kind = msg.get_type()
    if kind == "PARAM_REQUEST_LIST":
        return [param_value(params, n) for n in params.names()], []
    if kind == "PARAM_REQUEST_READ":
        name = params.name_at(msg.param_index) if msg.param_index >= 0 else decode_param_id(msg.param_id)
        if name is None or name not in params:
            return [], []
        return [param_value(params, name)], []
    if kind == "PARAM_SET":
        name = decode_param_id(msg.param_id)
        if name not in params:
            return [], []
        value = params.decode(name, msg.param_value, msg.param_type)
        if value is not None:
            params.set(name, value)
        return [], [param_value(params, name)]
    return [], []


def ftp_nak(msg: Any) -> Any:
    """Refuse any MAVFTP request so MAVProxy falls back to PARAM_REQUEST_LIST."""
    payload = list(msg.payload)
    seq = (payload[0] | (payload[1] << 8)) + 1
    opcode = payload[3]
    error = FTP_ERR_FILE_NOT_FOUND if opcode == FTP_OPEN_FILE_RO else FTP_ERR_UNKNOWN_COMMAND
    reply = [0] * 251
    reply[0], reply[1] = seq & 0xFF, (seq >> 8) & 0xFF
    reply[2] = payload[2]
    reply[3] = FTP_OPCODE_NAK
    reply[4] = 1
    reply[5] = opcode
    reply[12] = error
    return mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), reply)


def misc_reply(msg: Any, t_us: int, sysid: int) -> list[Any]:
    """Replies to PING, TIMESYNC, FILE_TRANSFER_PROTOCOL and MISSION_REQUEST_LIST."""
    kind = msg.get_type()
    if kind == "PING":
        if msg.target_system == 0:
            return [mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                 msg.get_srcComponent())]
        return []
    if kind == "TIMESYNC":
        if msg.tc1 == 0:
            return [mavlink.MAVLink_timesync_message(t_us * 1000, msg.ts1)]
        return []
    if kind == "FILE_TRANSFER_PROTOCOL":
        if msg.target_system in (0, sysid):
            return [ftp_nak(msg)]
        return []
    if kind == "MISSION_REQUEST_LIST":
        return [mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                      getattr(msg, "mission_type", 0))]
    return []
