"""Zenoh settings for a deployment across machines: TLS, user-password login, access control.

Every function here is pure (apart from :func:`read_password_file` and
:func:`write_usrpwd_dictionary`, which touch one file) and returns ``(json5 key, json5
value)`` pairs for :attr:`commflock.bus.session.BusConfig.extra`. Combine groups with
:func:`merge_settings`, which refuses two different values for one key.

The zenoh 1.x keys used (``transport/link/tls/*``, ``transport/auth/usrpwd/*``,
``access_control``; checked against the configuration schema of eclipse-zenoh 1.10.2 and
by experiment) and the access-control rule set of :func:`access_control_policy` (default
permission **deny**; an agent may put only on its own keys, a linked router not on this
router's own agents' keys) are tabulated in docs/security.md.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Literal, Mapping, Sequence

from commflock.bus import keys
from commflock.bus.errors import CommflockError

__all__ = [
    "Setting",
    "RoleIdentities",
    "IdentityMatch",
    "AGENT_KEYS",
    "tls_listen_settings",
    "tls_connect_settings",
    "usrpwd_client_settings",
    "usrpwd_router_settings",
    "access_control_policy",
    "access_control_settings",
    "merge_settings",
    "read_password_file",
    "write_usrpwd_dictionary",
]

Setting = tuple[str, str]
"""One ``(json5 key, json5 value)`` pair for :attr:`commflock.bus.session.BusConfig.extra`."""

IdentityMatch = Literal["username", "cert", "both"]
"""How an agent's identity is matched: its usrpwd user name, its certificate common
name (mTLS), or both at once (the session must carry both, and both must name it)."""

AGENT_KEYS = ("status",)
"""The keys under ``agent/<id>/`` that only agent ``<id>`` publishes."""

TLS = "transport/link/tls"
USRPWD = "transport/auth/usrpwd"
_IDENT = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")


@dataclass(frozen=True)
class RoleIdentities:
    """The identity (usrpwd user name or certificate common name) of each role.

    Attributes
    ----------
    world, radio, orchestrator, recorder : str
        Identities of the processes of those roles.
    viewer : str
        Identity of a live viewer (the Foxglove server of ``run --foxglove``): it may
        subscribe and receive, and nothing else (no put, no token, no query).
    operator : str
        Identity of the live commands (``commflock kill``, ``steer``, ``watch``): the
        only one that may put on ``operator/*``.
    agent_prefix : str
        Agent ``i`` is ``f"{agent_prefix}{i}"`` (default ``agent-3`` for agent 3).
    """

    world: str = "world"
    radio: str = "radio"
    orchestrator: str = "orchestrator"
    recorder: str = "recorder"
    viewer: str = "viewer"
    operator: str = "operator"
    agent_prefix: str = "agent-"

    def agent(self, agent_id: int) -> str:
        """The identity of agent ``agent_id``."""
        return f"{self.agent_prefix}{int(agent_id)}"

    def roles(self) -> dict[str, str]:
        """``{role: identity}`` for the five non-agent roles."""
        return {"world": self.world, "radio": self.radio, "orchestrator": self.orchestrator,
                "recorder": self.recorder, "operator": self.operator}


def _path_value(path: str | os.PathLike[str], what: str, hint: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise CommflockError(f"{what} {str(p)!r} is not a readable file: {hint}")
    return json.dumps(str(p.resolve()))


def tls_listen_settings(cert: str | os.PathLike[str], key: str | os.PathLike[str], *,
                        client_ca: str | os.PathLike[str] | None = None) -> tuple[Setting, ...]:
    """Settings for a node that listens on ``tls/`` endpoints.

    Parameters
    ----------
    cert, key : path
        PEM certificate (its subject alternative names must hold the host names or IP
        addresses the others put in ``--connect``) and its private key.
    client_ca : path, optional
        With a CA, mutual TLS: a client must present a certificate signed by it, and its
        common name becomes an identity the access control can match.

    Returns
    -------
    tuple of (str, str)
        ``listen_certificate``, ``listen_private_key`` (+ ``root_ca_certificate``,
        ``enable_mtls``).
    """
    hint = "make one with 'commflock security-init DIR' or pass the right --tls-cert/--tls-key"
    out = [(f"{TLS}/listen_certificate", _path_value(cert, "TLS certificate", hint)),
           (f"{TLS}/listen_private_key", _path_value(key, "TLS private key", hint))]
    if client_ca is not None:
        out += [(f"{TLS}/root_ca_certificate", _path_value(client_ca, "TLS CA certificate", hint)),
                (f"{TLS}/enable_mtls", "true")]
    return tuple(out)


def tls_connect_settings(ca: str | os.PathLike[str], *, cert: str | os.PathLike[str] | None = None,
                         key: str | os.PathLike[str] | None = None) -> tuple[Setting, ...]:
    """Settings for a node that connects to ``tls/`` endpoints.

    Parameters
    ----------
    ca : path
        The CA that signed the server's certificate; without it zenoh would only trust
        the public web CAs. The server's certificate must name the host being connected
        to (zenoh checks it).
    cert, key : path, optional
        A client certificate and key to present (mTLS); both or neither.

    Returns
    -------
    tuple of (str, str)
    """
    hint = "make one with 'commflock security-init DIR' or pass the right --tls-ca/--tls-cert/--tls-key"
    out = [(f"{TLS}/root_ca_certificate", _path_value(ca, "TLS CA certificate", hint))]
    if (cert is None) != (key is None):
        raise CommflockError("a client certificate needs both --tls-cert and --tls-key")
    if cert is not None and key is not None:
        out += [(f"{TLS}/connect_certificate", _path_value(cert, "TLS certificate", hint)),
                (f"{TLS}/connect_private_key", _path_value(key, "TLS private key", hint)),
                (f"{TLS}/enable_mtls", "true")]
    return tuple(out)


def _check_identity(name: str, what: str) -> str:
    if not _IDENT.match(name):
        raise CommflockError(f"{what} {name!r} must be 1-64 characters of letters, digits, '_', '.', '@', '-'")
    return name


def usrpwd_client_settings(user: str, password: str) -> tuple[Setting, ...]:
    """The login a node gives when it opens a session (``transport/auth/usrpwd``).

    Parameters
    ----------
    user : str
        The user name, which is the identity the access control matches
        (``agent-<id>``, ``world``, ...).
    password : str
        Its password; zenoh sends an HMAC of it, never the password, but the session
        itself is only encrypted over TLS.
    """
    _check_identity(user, "user name")
    if not password or "\n" in password:
        raise CommflockError(f"the password of {user!r} must be one non-empty line")
    return ((f"{USRPWD}/user", json.dumps(user)), (f"{USRPWD}/password", json.dumps(password)))


def usrpwd_router_settings(dictionary_file: str | os.PathLike[str], *, user: str | None = None,
                           password: str | None = None) -> tuple[Setting, ...]:
    """Settings for a router that admits only the logins listed in ``dictionary_file``.

    A session without a login, or with a wrong one, is refused when it opens (measured:
    ``zenoh.open`` of such a client raises). ``user``/``password`` are the router's own
    login towards a router it connects to, if that one asks for one.
    """
    out = [(f"{USRPWD}/dictionary_file",
            _path_value(dictionary_file, "user-password dictionary",
                        "write one 'user:password' line per identity (commflock security-init does)"))]
    if user is not None or password is not None:
        if user is None or password is None:
            raise CommflockError("a router's own login needs both --user and --password-file")
        out += list(usrpwd_client_settings(user, password))
    return tuple(out)


def _rule(rule_id: str, permission: str, flows: Sequence[str], messages: Sequence[str],
          key_exprs: Sequence[str]) -> dict:
    return {"id": rule_id, "permission": permission, "flows": list(flows), "messages": list(messages),
            "key_exprs": list(key_exprs)}


def _subject(subject_id: str, name: str, match: IdentityMatch) -> dict:
    subject: dict = {"id": subject_id}
    if match in ("username", "both"):
        subject["usernames"] = [name]
    if match in ("cert", "both"):
        subject["cert_common_names"] = [name]
    return subject


def access_control_policy(run: str, agent_ids: Iterable[int], roles: RoleIdentities = RoleIdentities(), *,
                          match: IdentityMatch = "username", routers: Sequence[str] = ()) -> dict:
    """The ``access_control`` value for the router that ``agent_ids`` connect to.

    Parameters
    ----------
    run : str
        The run's name; nothing outside ``commflock/<run>/`` is allowed.
    agent_ids : iterable of int
        The agents that connect to this router; each may publish only on its own
        ``agent/<id>/status`` and declare only its own ``alive`` token.
    roles : RoleIdentities
        Identities of world, radio, orchestrator, recorder and operator (those that
        connect here). Only the orchestrator may put on ``control/*``, only the operator
        on ``operator/*``.
    match : {"username", "cert", "both"}
        How agents and roles are recognised: usrpwd user name (needs the router's
        dictionary file), certificate common name (needs mTLS), or both together.
    routers : sequence of str
        Certificate common names of linked routers (other sites), recognised by their
        TLS certificate in either direction. They may forward anything of the run except
        puts and tokens of this router's own agents.

    Returns
    -------
    dict
        ``{enabled, default_permission, rules, subjects, policies}``; the rule set is in
        the module docstring.
    """
    try:
        keys.validate_run_name(run)
    except ValueError as exc:
        raise CommflockError(f"access control: {exc}") from None
    if match not in ("username", "cert", "both"):
        raise CommflockError(f"access control: match must be username, cert or both, got {match!r}")
    ids = sorted({int(i) for i in agent_ids})
    if any(i < 0 for i in ids):
        raise CommflockError(f"access control: agent ids must be >= 0, got {ids}")
    p = keys.run_prefix(run)
    role_names = roles.roles()
    names = [roles.agent(i) for i in ids] + list(role_names.values()) + [roles.viewer] + list(routers)
    for name in names:
        _check_identity(name, "identity")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise CommflockError(f"access control: identities {dupes} are given to more than one role or router; "
                             "give each process its own name")

    rules = [
        _rule("members-declare", "allow", ("ingress", "egress"),
              ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"), (f"{p}/**",)),
        _rule("members-receive", "allow", ("egress",),
              ("put", "liveliness_token", "declare_queryable", "query", "reply"), (f"{p}/**",)),
        _rule("members-query", "allow", ("ingress",), ("query",), (f"{p}/radio/**",)),
        _rule("world-put", "allow", ("ingress",), ("put",),
              (keys.clock(run), keys.world_state(run), keys.unresponsive(run), keys.world_log(run),
               f"{p}/agent/*/sense")),
        _rule("radio-put", "allow", ("ingress",), ("put",), (f"{p}/agent/*/link", f"{p}/agent/*/inbox", f"{p}/radio/**")),
        _rule("radio-serve", "allow", ("ingress",), ("declare_queryable", "reply"), (f"{p}/radio/**",)),
        _rule("orchestrator-put", "allow", ("ingress",), ("put",), (keys.events(run), keys.control_all(run))),
        _rule("operator-put", "allow", ("ingress",), ("put",), (keys.operator_all(run),)),
    ]
    # the operator's live commands are no process of the run: no token, no stats
    processes = [role for role in role_names if role != "operator"]
    rules += [_rule(f"{role}-token", "allow", ("ingress",), ("liveliness_token",), (keys.alive_role(run, role),))
              for role in processes]
    # every process reports its CPU and reject counts on its own stats key
    rules += [_rule(f"{role}-stats", "allow", ("ingress",), ("put",), (keys.stats(run, role, 0),))
              for role in processes if role != "orchestrator"]
    subjects = [_subject(f"role-{role}", name, match) for role, name in role_names.items()]
    viewer = _subject("role-viewer", roles.viewer, match)
    rule_ids = {r["id"] for r in rules}
    policies = [{"id": f"role-{role}", "subjects": [f"role-{role}"],
                 "rules": [r for r in (f"{role}-put", f"{role}-token", f"{role}-serve", f"{role}-stats")
                           if r in rule_ids]}
                for role in role_names]
    for i in ids:
        rules += [_rule(f"agent-{i}-put", "allow", ("ingress",), ("put",),
                        [f"{p}/agent/{i}/{k}" for k in AGENT_KEYS]),
                  _rule(f"agent-{i}-token", "allow", ("ingress",), ("liveliness_token",),
                        (keys.alive(run, "agent", i),)),
                  _rule(f"agent-{i}-stats", "allow", ("ingress",), ("put",), (keys.stats(run, "agent", i),))]
        subjects.append(_subject(f"agent-{i}", roles.agent(i), match))
        policies.append({"id": f"agent-{i}", "subjects": [f"agent-{i}"],
                         "rules": [f"agent-{i}-put", f"agent-{i}-token", f"agent-{i}-stats"]})
    if routers:
        rules.append(_rule("router-ingress", "allow", ("ingress",),
                           ("put", "declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
                            "liveliness_query", "declare_liveliness_subscriber"), (f"{p}/**",)))
        router_policy = ["router-ingress"]
        if ids:
            own = [f"{p}/agent/{i}/{k}" for i in ids for k in AGENT_KEYS] + [keys.alive(run, "agent", i) for i in ids]
            rules.append(_rule("router-no-spoof", "deny", ("ingress",), ("put", "liveliness_token"), own))
            router_policy.append("router-no-spoof")
        subjects += [{"id": f"router-{j}", "cert_common_names": [name]} for j, name in enumerate(routers)]
        policies.append({"id": "routers", "subjects": [f"router-{j}" for j in range(len(routers))],
                         "rules": router_policy})
    policies.append({"id": "members", "subjects": [s["id"] for s in subjects],
                     "rules": ["members-declare", "members-receive", "members-query"]})
    # the viewer only looks: it declares subscribers and receives, and is in no other policy
    subjects.append(viewer)
    policies.append({"id": "viewer", "subjects": ["role-viewer"], "rules": ["members-declare", "members-receive"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def access_control_settings(run: str, agent_ids: Iterable[int], roles: RoleIdentities = RoleIdentities(), *,
                            match: IdentityMatch = "username", routers: Sequence[str] = ()) -> tuple[Setting, ...]:
    """:func:`access_control_policy` as the one ``("access_control", json5)`` setting."""
    policy = access_control_policy(run, agent_ids, roles, match=match, routers=routers)
    return (("access_control", json.dumps(policy)),)


def merge_settings(*groups: Iterable[Setting]) -> tuple[Setting, ...]:
    """Concatenate setting groups, dropping exact repeats, refusing two values for one key.

    Raises
    ------
    CommflockError
        When two groups set one key differently, e.g. two different CAs: zenoh holds one
        ``root_ca_certificate`` per session, used both to check clients (mTLS) and the
        routers it connects to, so one CA must have signed every certificate.
    """
    out: dict[str, str] = {}
    for group in groups:
        for key, value in group:
            if key in out and out[key] != value:
                raise CommflockError(f"zenoh setting {key} given twice ({out[key]} and {value}); one session has "
                                     "one value for it: use a single CA for every certificate of the deployment")
            out[key] = value
    return tuple(out.items())


def read_password_file(path: str | os.PathLike[str]) -> str:
    """The password in the first line of ``path`` (so it never shows in ``ps``)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise CommflockError(f"password file {str(p)!r} cannot be read ({exc.strerror}); write the password "
                             "on its first line, readable only by you (chmod 600)") from None
    if not lines or not lines[0].strip():
        raise CommflockError(f"password file {str(p)!r} is empty: write the password on its first line")
    return lines[0].strip()


def write_usrpwd_dictionary(path: str | os.PathLike[str], credentials: Mapping[str, str]) -> Path:
    """Write a router's dictionary file: one ``user:password`` line each, mode 0600.

    Parameters
    ----------
    path : path
        Where to write.
    credentials : mapping of str to str
        ``{user: password}``; a user name cannot contain ``:``.
    """
    lines = []
    for user, password in credentials.items():
        _check_identity(user, "user name")
        if not password or "\n" in password:
            raise CommflockError(f"the password of {user!r} must be one non-empty line")
        lines.append(f"{user}:{password}\n")
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.writelines(lines)
    return p
