"""From the security options of ``commflock router`` / ``commflock agent`` to zenoh settings.

The CLI only parses; this module checks that the options fit together (a ``tls/``
endpoint needs certificates, access control by user name needs the dictionary file, ...)
and says how to fix them when they do not, then builds the settings with
:mod:`commflock.bus.security`. ``commflock security-init`` (:func:`security_init`) writes a
throwaway CA, certificates and passwords for a first try.
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from commflock.bus.errors import CommflockError
from commflock.bus.pki import make_throwaway_pki
from commflock.bus.security import (
    RoleIdentities,
    Setting,
    access_control_settings,
    merge_settings,
    read_password_file,
    tls_connect_settings,
    tls_listen_settings,
    usrpwd_client_settings,
    usrpwd_router_settings,
    write_usrpwd_dictionary,
)

__all__ = ["SecurityOptions", "SecuritySetup", "parse_ids", "parse_names", "router_setup", "client_setup",
           "security_init"]


@dataclass(frozen=True)
class SecurityOptions:
    """The security options of one command (all off by default).

    Attributes
    ----------
    tls_ca, tls_cert, tls_key : Path, optional
        CA that signed the other side's certificate; this node's certificate and key.
    user, password_file : optional
        This node's login (the password on the first line of the file).
    usrpwd_dict : Path, optional
        Routers: the ``user:password`` file of the logins it admits.
    acl_run : str, optional
        Routers: enforce the run's access-control policy for this run.
    acl_agents : tuple of int
        Routers: the agents that connect to this router.
    acl_routers : tuple of str
        Routers: certificate common names of the linked routers (other sites).
    acl_match : str
        ``username``, ``cert`` or ``both``: how agents and roles are recognised.
    """

    tls_ca: Path | None = None
    tls_cert: Path | None = None
    tls_key: Path | None = None
    user: str | None = None
    password_file: Path | None = None
    usrpwd_dict: Path | None = None
    acl_run: str | None = None
    acl_agents: tuple[int, ...] = ()
    acl_routers: tuple[str, ...] = ()
    acl_match: str = "username"

    def enabled(self) -> bool:
        """Whether any security option was given."""
        return any(v not in (None, ()) for k, v in vars(self).items() if k != "acl_match")


@dataclass(frozen=True)
class SecuritySetup:
    """Settings for :attr:`commflock.bus.session.BusConfig.extra`, with what to tell the user.

    Attributes
    ----------
    extra : tuple of (str, str)
        The zenoh settings.
    summary : tuple of str
        One line per protection in force.
    warnings : tuple of str
        Weak spots of this combination (e.g. a login without TLS).
    """

    extra: tuple[Setting, ...] = ()
    summary: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()


def parse_ids(text: str | None, option: str = "--acl-agents") -> tuple[int, ...]:
    """``"4,5,10-12"`` -> ``(4, 5, 10, 11, 12)``."""
    out: set[int] = set()
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                out.update(range(lo, hi + 1))
            else:
                out.add(int(part))
        except ValueError:
            raise CommflockError(f"{option}: {part!r} is not an agent id or a range like 4-7") from None
    if any(i < 0 for i in out):
        raise CommflockError(f"{option}: agent ids are >= 0")
    return tuple(sorted(out))


def parse_names(text: str | None) -> tuple[str, ...]:
    """``"site-a, site-b"`` -> ``("site-a", "site-b")``."""
    return tuple(v.strip() for v in (text or "").split(",") if v.strip())


def _tls(endpoints: Sequence[str]) -> list[str]:
    return [e for e in endpoints if e.startswith("tls/")]


def _login(opts: SecurityOptions) -> tuple[str, str] | None:
    if (opts.user is None) != (opts.password_file is None):
        raise CommflockError("a login needs both --user NAME and --password-file FILE")
    if opts.user is None or opts.password_file is None:
        return None
    return opts.user, read_password_file(opts.password_file)


def _check_tls_options(opts: SecurityOptions, listen: Sequence[str], connect: Sequence[str]) -> None:
    if (opts.tls_cert is None) != (opts.tls_key is None):
        raise CommflockError("--tls-cert and --tls-key go together: give both")
    if (opts.tls_ca or opts.tls_cert) and not (_tls(listen) or _tls(connect)):
        raise CommflockError("--tls-ca/--tls-cert/--tls-key have no effect without a tls/ endpoint: write "
                             "--listen/--connect as tls/HOST:PORT")
    if _tls(connect) and opts.tls_ca is None:
        raise CommflockError(f"connecting to {_tls(connect)[0]} needs --tls-ca FILE, the CA that signed that "
                             "router's certificate")


def router_setup(opts: SecurityOptions, listen: Sequence[str], connect: Sequence[str]) -> SecuritySetup:
    """Settings for ``commflock router``.

    With ``tls/`` listen endpoints the router presents ``--tls-cert``; with ``--tls-ca``
    as well it demands a client certificate signed by that CA (mTLS) and checks the
    routers it connects to against it. ``--usrpwd-dict`` admits only listed logins;
    ``--acl-run`` enforces :func:`commflock.bus.security.access_control_policy`.
    """
    if not opts.enabled():
        return SecuritySetup()
    _check_tls_options(opts, listen, connect)
    groups: list[tuple[Setting, ...]] = []
    summary: list[str] = []
    warnings: list[str] = []
    mtls = bool(_tls(listen)) and opts.tls_ca is not None
    if _tls(listen):
        if opts.tls_cert is None or opts.tls_key is None:
            raise CommflockError(f"listening on {_tls(listen)[0]} needs --tls-cert FILE and --tls-key FILE")
        groups.append(tls_listen_settings(opts.tls_cert, opts.tls_key, client_ca=opts.tls_ca))
        summary.append("TLS on " + ", ".join(_tls(listen)) +
                       (" (mTLS: clients need a certificate from the CA)" if mtls else ""))
        if len(_tls(listen)) < len(listen):
            warnings.append("some listen endpoints are not tls/: what crosses them is not encrypted")
    if _tls(connect):
        groups.append(tls_connect_settings(opts.tls_ca, cert=opts.tls_cert, key=opts.tls_key))  # type: ignore[arg-type]
        summary.append("TLS to " + ", ".join(_tls(connect)) + " (server certificate checked against the CA)")
    login = _login(opts)
    if opts.usrpwd_dict is not None:
        groups.append(usrpwd_router_settings(opts.usrpwd_dict, user=login[0] if login else None,
                                             password=login[1] if login else None))
        summary.append(f"logins required (usrpwd, {opts.usrpwd_dict})")
        if not _tls(listen):
            warnings.append("usrpwd without TLS: logins are checked but traffic is in clear and can be tampered with")
    elif login is not None:
        groups.append(usrpwd_client_settings(*login))
        summary.append(f"logs in upstream as {login[0]}")
    if (opts.acl_agents or opts.acl_routers) and opts.acl_run is None:
        raise CommflockError("--acl-agents/--acl-routers need --acl-run RUN, the run whose keys they protect")
    if opts.acl_run is not None:
        if not opts.acl_agents and not opts.acl_routers:
            raise CommflockError("--acl-run needs --acl-agents IDS (e.g. 4,5 or 10-19): the agents that connect here")
        if opts.acl_match in ("username", "both") and opts.usrpwd_dict is None:
            raise CommflockError("access control by user name needs --usrpwd-dict FILE (zenoh only knows a "
                                 "client's user name after checking its password); or use --acl-match cert")
        if opts.acl_match in ("cert", "both") and not mtls:
            raise CommflockError("access control by certificate needs mTLS: a tls/ --listen endpoint with "
                                 "--tls-ca, --tls-cert and --tls-key")
        if opts.acl_routers and opts.tls_ca is None:
            raise CommflockError("--acl-routers names routers by their TLS certificate: link the routers over "
                                 "tls/ with --tls-ca, --tls-cert and --tls-key")
        groups.append(access_control_settings(opts.acl_run, opts.acl_agents, RoleIdentities(),
                                              match=opts.acl_match, routers=opts.acl_routers))  # type: ignore[arg-type]
        summary.append(f"access control for run {opts.acl_run}: agents {list(opts.acl_agents)} by "
                       f"{opts.acl_match}" + (f", linked routers {list(opts.acl_routers)}" if opts.acl_routers else ""))
    return SecuritySetup(merge_settings(*groups), tuple(summary), tuple(warnings))


def client_setup(opts: SecurityOptions, connect: Sequence[str]) -> SecuritySetup:
    """Settings for ``commflock agent`` (a client): TLS to the router, optional mTLS, login."""
    if not opts.enabled():
        return SecuritySetup()
    if opts.usrpwd_dict or opts.acl_run or opts.acl_agents or opts.acl_routers:
        raise CommflockError("--usrpwd-dict and --acl-* are router options")
    _check_tls_options(opts, (), connect)
    groups: list[tuple[Setting, ...]] = []
    summary: list[str] = []
    warnings: list[str] = []
    if _tls(connect):
        groups.append(tls_connect_settings(opts.tls_ca, cert=opts.tls_cert, key=opts.tls_key))  # type: ignore[arg-type]
        summary.append("TLS to " + ", ".join(_tls(connect)) + (" with a client certificate" if opts.tls_cert else ""))
    login = _login(opts)
    if login is not None:
        groups.append(usrpwd_client_settings(*login))
        summary.append(f"logs in as {login[0]}")
        if not _tls(connect):
            warnings.append("a login without TLS: the session is not encrypted")
    return SecuritySetup(merge_settings(*groups), tuple(summary), tuple(warnings))


def security_init(directory: str | Path, *, agents: Sequence[int], sites: Sequence[str],
                  hosts: Sequence[str], roles: RoleIdentities = RoleIdentities(), days: int = 30) -> dict[str, Path]:
    """Write a throwaway CA, certificates, passwords and a usrpwd dictionary for a first try.

    Parameters
    ----------
    directory : path
        Gets ``ca.pem`` (+ ``ca.key``), ``<name>.pem``/``<name>.key`` for every site and
        agent, ``passwords/<name>`` (mode 0600) for every agent and role, and
        ``usrpwd.txt``, the dictionary for the routers.
    agents : sequence of int
        Agent ids (identities ``agent-<id>``).
    sites : sequence of str
        Router names, used as their certificates' common names.
    hosts : sequence of str
        Host names / IP addresses the routers are reached at (in every certificate).
    roles : RoleIdentities
        Names of the roles and the agent prefix.
    days : int
        Certificate validity.

    Returns
    -------
    dict of str to Path
        ``{"ca": ..., "dictionary": ..., "passwords": ...}``.
    """
    out = Path(directory)
    agent_names = [roles.agent(i) for i in agents]
    pki = make_throwaway_pki(out, [*sites, *agent_names], hosts=hosts, days=days)
    pw_dir = out / "passwords"
    pw_dir.mkdir(parents=True, exist_ok=True)
    pw_dir.chmod(0o700)
    creds = {name: secrets.token_urlsafe(18) for name in [*agent_names, *roles.roles().values(), *sites]}
    for name, password in creds.items():
        fd = os.open(pw_dir / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(password + "\n")
    dictionary = write_usrpwd_dictionary(out / "usrpwd.txt", creds)
    return {"ca": pki.ca.cert, "dictionary": dictionary, "passwords": pw_dir}
