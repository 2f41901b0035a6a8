"""Security options of ``router`` and ``agent``: from arguments to a setup, and its report."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from commflock.orchestrator.runtime.security_options import SecurityOptions

__all__ = ["security_options", "report_security"]


def security_options(args: argparse.Namespace) -> "SecurityOptions":
    """The TLS, login and access-control options of a parsed ``router`` or ``agent`` command."""
    from commflock.orchestrator.runtime.security_options import SecurityOptions, parse_ids, parse_names

    return SecurityOptions(
        tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key, user=args.user,
        password_file=args.password_file, usrpwd_dict=getattr(args, "usrpwd_dict", None),
        acl_run=getattr(args, "acl_run", None), acl_agents=parse_ids(getattr(args, "acl_agents", None)),
        acl_routers=parse_names(getattr(args, "acl_routers", None)), acl_match=getattr(args, "acl_match", "username"))


def report_security(setup) -> None:
    """Print what a security setup enables (stdout) and what it warns about (stderr)."""
    for line in setup.summary:
        print(f"security: {line}", flush=True)
    for line in setup.warnings:
        print(f"commflock: warning: {line}", file=sys.stderr, flush=True)
