"""Who is who on the fleet's Zenoh network, and what each role may publish.

One user per process: ``agent-<i>``, ``world``, ``supervisor``. The router's access control
(when zenoh supports it, as 1.10 does) lets agent i put only under ``mass/<fleet>/agent/<i>/``
(its state, status and liveliness token), the world only on the truth and clock keys, and the
supervisor nothing; everyone may subscribe under ``mass/**``. The fleet id is random per run,
so it is a wildcard here.

Over TLS the router is a role too (``router``): it has a certificate, but no Zenoh user.
"""

from __future__ import annotations

WORLD_ROLE = "world"
SUPERVISOR_ROLE = "supervisor"
ROUTER_ROLE = "router"


def agent_role(agent_id: int) -> str:
    """``agent-<id>``."""
    return f"agent-{agent_id}"


def fleet_roles(agent_count: int) -> tuple[str, ...]:
    """Every role of a fleet of ``agent_count`` agents."""
    return (*(agent_role(i) for i in range(1, agent_count + 1)), WORLD_ROLE, SUPERVISOR_ROLE)


def certificate_roles(agent_count: int) -> tuple[str, ...]:
    """Every role that gets a TLS certificate: the Zenoh users, then the router."""
    return (*fleet_roles(agent_count), ROUTER_ROLE)


def writable_keys(role: str) -> tuple[str, ...]:
    """Key expressions ``role`` may put on (and declare liveliness tokens on)."""
    if role == WORLD_ROLE:
        return ("mass/*/world/**", "mass/*/clock/**")
    if role == SUPERVISOR_ROLE:
        return ()
    prefix, _, number = role.partition("-")
    if prefix == "agent" and number.isdigit():
        return (f"mass/*/agent/{int(number)}/**",)
    raise ValueError(f"unknown fleet role {role!r}")
