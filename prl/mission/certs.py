"""`prl certs machine`: one machine's share of a certificates folder (deploy/zenoh/make_certs.sh), to copy there.

It writes exactly what that machine's nodes need: each named node's certificate, key and password, the CA's
certificate (ca.pem), and the router's user list if the machine runs a router. Never the CA's key: no node
needs it, and make_certs.sh keeps it in a folder of its own.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from common.errors import PrlError

NODE_FILES = (".pem", ".key", ".password")


class CertsError(PrlError):
    """A certificates folder that lacks what a machine needs, or a destination that would mix machines."""


def machine_files(certs: Path, nodes: list[str]) -> list[Path]:
    """The files of `certs` that a machine running `nodes` needs; CertsError naming every one that is missing."""
    if not nodes:
        raise CertsError("name the machine's nodes, e.g. world recorder supervisor router (or agent-3, host-1-150)")
    wanted = [certs / "ca.pem", *(certs / f"{n}{ext}" for n in nodes for ext in NODE_FILES)]
    if "router" in nodes:
        wanted.append(certs / "users.txt")
    missing = [p.name for p in wanted if not p.is_file()]
    if missing:
        raise CertsError(f"{certs}: missing {', '.join(missing)} (make them with make_certs.sh, AGENTS= / "
                         f"IDENTITIES= naming these nodes)")
    return wanted


def write_machine(certs: Path, nodes: list[str], to: Path) -> list[Path]:
    """Copy one machine's files from `certs` into the new or empty folder `to` (private: 0700, keys 0600)."""
    files = machine_files(certs, nodes)
    if to.exists() and any(to.iterdir()):
        raise CertsError(f"{to}: not empty; give a new folder for this machine's files")
    to.mkdir(parents=True, exist_ok=True)
    to.chmod(0o700)
    written = []
    for src in files:
        dst = to / src.name
        shutil.copyfile(src, dst)
        dst.chmod(0o644 if src.suffix == ".pem" else 0o600)
        written.append(dst)
    return written
