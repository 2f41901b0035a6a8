"""Counting what a router's access control refuses, from zenoh's trace lines.

The eclipse-zenoh 1.10 wheel has no counter of access-control drops (its metrics hold only
``zenoh_build_info``), but at ``zenoh::net::routing::interceptor::access_control=trace``
the router writes one line per decision. Measured on that wheel:

- a message on a key expression sent in full (``session.put``, a subscriber's or query's
  declaration): ``<zid> on <subject> is unauthorized to Put (ingress) on <key>``, where
  ``<subject>`` is ``Interface(lo)+Username(agent-0)+Transport(Tcp)+<zid>``;
- a message on a declared key expression (a publisher's put, a liveliness token):
  ``Using cached result: <zid> is unauthorized to Liveliness Token (ingress) on <key>``;
- when a key expression is declared, ``ACL (ingress): caching permissions for `<key>` ...``
  followed on the same thread by one line for each of nine message kinds, whether or not
  any such message is ever sent: these are evaluations, not refusals, and are skipped.

Allowed messages print the same lines with ``is authorized``. A login is matched by one
subject of :func:`commflock.bus.security.access_control_policy`, so each refusal prints
one line; the login of a ``Using cached result`` line (which names only the zid) is the
one an earlier line of the same zid named.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ACL_TARGET", "ACL_DIRECTIVE", "AclTraceCounter", "key_family"]

#: the tracing target of zenoh's access-control interceptor
ACL_TARGET = "zenoh::net::routing::interceptor::access_control"
#: the ``RUST_LOG`` directive that makes a router print its access-control decisions
ACL_DIRECTIVE = f"{ACL_TARGET}=trace"

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_THREAD = re.compile(r"ThreadId\((\d+)\)")
_DECISION = re.compile(r"(?P<cached>Using cached result: )?(?P<zid>[0-9a-f]+)(?: on (?P<subject>\S+))? "
                       r"is (?P<un>un)?authorized to (?P<label>[A-Za-z/ ]+?) \((?P<flow>ingress|egress)\) "
                       r"on (?P<key>\S+)\s*$")
_CACHING = re.compile(r"ACL \((?P<flow>ingress|egress)\): caching permissions for `(?P<key>[^`]*)`")
_USERNAME = re.compile(r"Username\(([^)]*)\)")
#: what a cache evaluation prints, in its order (zenoh's ``compute_keyexpr_cache``)
_CACHE_LABELS = ("Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber", "Declare/Undeclare Queryable",
                 "Declare/Undeclare Liveliness Token", "Liveliness Query", "Declare Liveliness Subscriber")
_NUMBER = re.compile(r"^\d+$")
_ENABLED = "Access control is enabled"


def key_family(key: str, run: str) -> str:
    """``key`` without the run's prefix, numeric chunks as ``*`` (``agent/*/status``).

    Keys outside ``commflock/<run>/`` are all one family, ``(outside the run)``, so a
    client cannot grow the summary by naming new keys.

    >>> key_family("commflock/r1/agent/3/status", "r1")
    'agent/*/status'
    >>> key_family("other/x", "r1")
    '(outside the run)'
    """
    prefix = f"commflock/{run}/"
    if not key.startswith(prefix):
        return "(outside the run)"
    return "/".join("*" if _NUMBER.match(chunk) else chunk for chunk in key[len(prefix):].split("/"))


@dataclass
class _Evaluation:
    """A cache evaluation under way on one thread: its key and the index of its last label."""

    key: str
    flow: str
    last: int = -1


@dataclass
class AclTraceCounter:
    """Refusals of one run's router, by login, message kind, flow and key family.

    Feed it every line of the ``access_control`` target (:meth:`feed`); other lines are
    ignored. Not thread-safe: one reader feeds it.

    Attributes
    ----------
    run : str
        The run whose key prefix is stripped from the families.
    """

    run: str
    _counts: Counter = field(default_factory=Counter)
    _logins: dict[str, str] = field(default_factory=dict)
    _evaluating: dict[str, _Evaluation] = field(default_factory=dict)
    #: a router with access control has printed its start: the trace reaches this counter
    live: bool = False

    def feed(self, line: str) -> None:
        """Take one trace line (ANSI colours allowed)."""
        # the common line, a message allowed, matters only inside an evaluation: skip it cheaply
        if not self._evaluating and "unauthorized" not in line and "caching" not in line and "enabled" not in line:
            return
        text = _ANSI.sub("", line)
        if ACL_TARGET not in text:
            return
        if _ENABLED in text:
            self.live = True
            return
        thread_match = _THREAD.search(text)
        thread = thread_match.group(1) if thread_match else ""
        caching = _CACHING.search(text)
        if caching:
            self._evaluating[thread] = _Evaluation(caching.group("key"), caching.group("flow"))
            return
        decision = _DECISION.search(text)
        if decision is None:
            return
        zid, subject = decision.group("zid"), decision.group("subject")
        if subject:
            login = _USERNAME.search(subject)
            if login:
                self._logins[zid] = login.group(1)
        if self._is_evaluation(thread, decision):
            return
        if decision.group("un"):
            kind = decision.group("label").lower().replace(" ", "_")
            login = self._logins.get(zid, f"zid {zid}")
            self._counts[(login, kind, decision.group("flow"), key_family(decision.group("key"), self.run))] += 1

    def _is_evaluation(self, thread: str, decision: re.Match) -> bool:
        """Whether ``decision`` is a line of the cache evaluation under way on ``thread``."""
        evaluation = self._evaluating.get(thread)
        if evaluation is None:
            return False
        label = decision.group("label")
        if (decision.group("cached") or decision.group("key") != evaluation.key
                or decision.group("flow") != evaluation.flow or label not in _CACHE_LABELS
                or _CACHE_LABELS.index(label) <= evaluation.last):
            del self._evaluating[thread]
            return False
        evaluation.last = _CACHE_LABELS.index(label)
        if evaluation.last == len(_CACHE_LABELS) - 1:
            del self._evaluating[thread]
        return True

    @property
    def total(self) -> int:
        """All refusals counted so far."""
        return sum(self._counts.values())

    def summary(self) -> dict[str, Any]:
        """``{"total": n, "rows": [{login, kind, flow, key_family, count}, ...]}``, rows sorted."""
        rows = [{"login": login, "kind": kind, "flow": flow, "key_family": family, "count": n}
                for (login, kind, flow, family), n in sorted(self._counts.items())]
        return {"total": self.total, "rows": rows}
