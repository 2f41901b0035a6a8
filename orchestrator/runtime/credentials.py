"""A run's own credentials: the closed local bus.

Every run makes a fresh login (user name and password) for each of its processes and an
``operator`` login for the live commands of the user who started it (``commflock kill``,
``steer``, ``watch``), and a ``viewer`` login that may only subscribe (the Foxglove server
of ``run --foxglove``). They are written, with the router's user-password dictionary, to a
folder only that user can enter (0700, files 0600), and removed when the run ends. They
reach the children through the fork server's socket, never a command line or an
environment. The router admits only these logins and enforces
:func:`commflock.bus.security.access_control_policy`: each process may put only on its
own keys and declare only its own liveliness token.
"""

from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable

from commflock.bus.security import (RoleIdentities, access_control_settings, merge_settings,
                                    read_password_file, usrpwd_client_settings, usrpwd_router_settings,
                                    write_usrpwd_dictionary)
from commflock.bus.session import BusConfig

__all__ = ["RunCredentials", "LOCAL_ROLES", "OPERATOR", "operator_settings"]

#: identities of a local run; the live commands log in as the operator
OPERATOR = "operator"
LOCAL_ROLES = RoleIdentities(operator=OPERATOR)
_DICTIONARY = "usrpwd.txt"


@dataclass(frozen=True)
class RunCredentials:
    """The logins of one run and the folder that holds them.

    Attributes
    ----------
    folder : Path
        0700 folder with ``usrpwd.txt`` (the router's dictionary) and one
        ``<identity>.password`` file per login.
    passwords : dict of str to str
        ``{identity: password}``.
    """

    folder: Path
    passwords: dict[str, str]

    @classmethod
    def create(cls, run: str, agent_ids: Iterable[int]) -> "RunCredentials":
        """Fresh logins for ``run``'s processes (passwords from the OS's CSPRNG, 192 bits)."""
        folder = Path(tempfile.mkdtemp(prefix=f"commflock-{run}-"))  # mkdtemp makes it 0700
        names = ([LOCAL_ROLES.agent(i) for i in sorted(set(agent_ids))] + list(LOCAL_ROLES.roles().values())
                 + [LOCAL_ROLES.viewer])
        passwords = {name: secrets.token_urlsafe(24) for name in names}
        write_usrpwd_dictionary(folder / _DICTIONARY, passwords)
        for name, password in passwords.items():
            fd = os.open(folder / f"{name}.password", os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as fh:
                fh.write(password + "\n")
        return cls(folder, passwords)

    def router_settings(self, run: str, agent_ids: Iterable[int]) -> tuple[tuple[str, str], ...]:
        """The router's login dictionary and access control for ``agent_ids``."""
        return merge_settings(usrpwd_router_settings(self.folder / _DICTIONARY),
                              access_control_settings(run, agent_ids, LOCAL_ROLES))

    def client(self, bus: BusConfig, identity: str) -> BusConfig:
        """``bus`` with the login of ``identity`` added."""
        login = usrpwd_client_settings(identity, self.passwords[identity])
        return replace(bus, extra=merge_settings(bus.extra, login))

    def password_file(self, identity: str) -> Path:
        """The 0600 file holding ``identity``'s password (for ``--password-file``)."""
        return self.folder / f"{identity}.password"

    def remove(self) -> None:
        """Delete the folder and every secret in it."""
        shutil.rmtree(self.folder, ignore_errors=True)


def operator_settings(folder: str | Path) -> tuple[tuple[str, str], ...]:
    """The operator's login of a live run whose credentials are in ``folder``."""
    return usrpwd_client_settings(OPERATOR, read_password_file(Path(folder) / f"{OPERATOR}.password"))
