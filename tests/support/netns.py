"""Test hosts in network namespaces: namespaces and veth pairs a test creates inside them (never touching the
host's interfaces, routes or firewall), processes started in them and ended by PID, namespaces deleted even on
failure. Needs root and `ip netns` (the fixture skips otherwise)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from tests.support.cluster import PRL, stop_all


def addr(cidr: str) -> str:
    return cidr.split("/")[0]


def ip(*args: str, timeout_s: float = 10) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=timeout_s)


def check_ip(*args: str) -> None:
    result = ip(*args)
    assert result.returncode == 0, f"ip {' '.join(args)} failed: {result.stderr.strip()}"


def tx_bytes(ns: str, dev: str) -> int:
    result = ip("-j", "-s", "-n", ns, "link", "show", "dev", dev)
    assert result.returncode == 0, f"ip -s link show {dev} in {ns} failed: {result.stderr.strip()}"
    return json.loads(result.stdout)[0]["stats64"]["tx"]["bytes"]


class Hosts:
    """Namespaces and processes started by one test; `close` ends every process by PID, then deletes
    every namespace."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.prefix = f"prlt{os.getpid()}-{uuid.uuid4().hex[:4]}-"
        self.netns: list[str] = []
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def ns(self, short: str) -> str:
        return self.prefix + short

    def add_netns(self, short: str) -> str:
        name = self.ns(short)
        result = ip("netns", "add", name)
        if result.returncode != 0:
            return result.stderr.strip() or f"exit {result.returncode}"
        self.netns.append(name)
        check_ip("-n", name, "link", "set", "lo", "up")
        return ""

    def link(self, ns1: str, dev1: str, cidr1: str, ns2: str, dev2: str, cidr2: str) -> str:
        """A veth pair created directly inside the two namespaces (never in the host's)."""
        result = ip("-n", self.ns(ns1), "link", "add", dev1, "type", "veth", "peer", "name", dev2,
                    "netns", self.ns(ns2))
        if result.returncode != 0:
            return result.stderr.strip() or f"exit {result.returncode}"
        for ns, dev, cidr in ((ns1, dev1, cidr1), (ns2, dev2, cidr2)):
            check_ip("-n", self.ns(ns), "addr", "add", cidr, "dev", dev)
            check_ip("-n", self.ns(ns), "link", "set", dev, "up")
        return ""

    def lan(self, members: list[tuple[str, str]]) -> str:
        """One Ethernet segment: a bridge in a namespace of its own (`lan`), each member namespace joined to it by a
        veth pair (`eth0` in the member, with its address/prefix); every member reaches every other directly."""
        error = self.add_netns("lan")
        if error:
            return error
        check_ip("-n", self.ns("lan"), "link", "add", "br0", "type", "bridge")
        check_ip("-n", self.ns("lan"), "link", "set", "br0", "up")
        for short, cidr in members:
            port = f"p-{short}"
            result = ip("-n", self.ns(short), "link", "add", "eth0", "type", "veth", "peer", "name", port, "netns",
                        self.ns("lan"))
            if result.returncode != 0:
                return result.stderr.strip() or f"exit {result.returncode}"
            check_ip("-n", self.ns(short), "addr", "add", cidr, "dev", "eth0")
            check_ip("-n", self.ns(short), "link", "set", "eth0", "up")
            check_ip("-n", self.ns("lan"), "link", "set", port, "master", "br0")
            check_ip("-n", self.ns("lan"), "link", "set", port, "up")
        return ""

    def start(self, ns: str, name: str, *args: str, argv: tuple[str, ...] = tuple(PRL)) -> subprocess.Popen:
        """`prl <args>` (or `argv + args`) in namespace `ns`, logging to <name>.log."""
        log = open(self.folder / f"{name}.log", "wb")
        # `ip netns exec` enters the namespace and execs: the PID is the process itself
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns(ns), *argv, *args], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        log.close()
        self.procs.append((name, proc))
        return proc

    def router(self, ns: str, listen: list[str], connect: tuple[str, ...] | list[str] = ()) -> subprocess.Popen:
        args = [a for e in listen for a in ("--listen", e)] + [a for e in connect for a in ("--connect", e)]
        proc = self.start(ns, f"router-{ns}", "router", *args)
        self.wait_for_log(f"router-{ns}", "READY", 15)
        return proc

    def log(self, name: str) -> str:
        path = self.folder / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def tail(self, name: str) -> str:
        return f"--- {name}.log (tail) ---\n{self.log(name)[-3000:]}"

    def wait_for_log(self, name: str, text: str, timeout_s: float) -> None:
        proc = next(p for n, p in self.procs if n == name)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log(name):
                return
            if proc.poll() is not None:
                raise AssertionError(f"{name} exited with {proc.returncode} before {text!r}:\n{self.tail(name)}")
            time.sleep(0.05)
        raise AssertionError(f"{name}: {text!r} not in its log after {timeout_s} s:\n{self.tail(name)}")

    def wait(self, proc: subprocess.Popen, timeout_s: float) -> int:
        name = next(n for n, p in self.procs if p is proc)
        try:
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            others = "\n".join(self.tail(n) for n, _ in self.procs if n != name)
            raise AssertionError(f"{name} still running after {timeout_s} s:\n{self.tail(name)}\n{others}") from None

    def close(self) -> None:
        try:
            stop_all([proc for _, proc in self.procs])
        finally:
            for name in reversed(self.netns):   # also removes the veth pairs inside
                try:
                    ip("netns", "del", name)
                except subprocess.TimeoutExpired:
                    pass


def make_hosts(tmp_path: Path, namespaces: tuple[str, ...], links: list[tuple[str, ...]],
               lan: list[tuple[str, str]] | None = None):
    """A generator for a fixture: the namespaces (the first one's failure skips), joined by `links` (veth pairs)
    or on one `lan` (a bridge: (namespace, address/prefix) of each member)."""
    if os.geteuid() != 0:
        pytest.skip("needs root for ip netns")
    if shutil.which("ip") is None:
        pytest.skip("iproute2 `ip` not installed")
    h = Hosts(tmp_path)
    try:
        error = h.add_netns(namespaces[0])
        if error:
            pytest.skip(f"ip netns unavailable: {error}")
        for short in namespaces[1:]:
            assert not h.add_netns(short), f"ip netns add {h.ns(short)} failed"
        for link in links:
            error = h.link(*link)
            if error:
                pytest.skip(f"veth pairs unavailable: {error}")
        if lan:
            error = h.lan(lan)
            if error:
                pytest.skip(f"a bridge of veth pairs unavailable: {error}")
        yield h
    finally:
        h.close()
