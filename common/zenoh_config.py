"""The zenoh configs of every process: the json5 files of deploy/zenoh (shipped as `common.zenoh_configs`) with
explicit listen and connect endpoints applied, and the secure profile's credentials and access control.

Multicast scouting and gossip stay off in every file, and clients listen nowhere. The router's access control
grants each agent identity exactly the keys its UAVs publish (`keys.published_by_agent`, from `keys.TOPICS`).
"""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path

import zenoh

from common import keys
from common.errors import PrlError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})$")


class EndpointError(PrlError):
    """An endpoint that is not `proto/host:port`."""


class CredentialsError(PrlError):
    """The secure profile's certificates or passwords are missing."""


def check_endpoint(endpoint: str, secure: bool = False) -> str:
    m = _ENDPOINT.match(endpoint)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise EndpointError(f"endpoint {endpoint!r}: expected proto/host:port, e.g. {DEFAULT_ENDPOINT}")
    if secure and m.group(1) != "tls":
        raise EndpointError(f"endpoint {endpoint!r}: the secure profile needs tls/ endpoints")
    return endpoint


def load_config(role: str, listen: list[str] | None = None, connect: list[str] | None = None,
                certs: Path | None = None, identity: str = "") -> zenoh.Config:
    """The deploy/zenoh/{role}.json5 config with explicit listen/connect endpoints applied; with `certs`
    (a folder made by make_certs.sh) the secure profile deploy/zenoh/secure/{role}.json5, with `identity`'s
    certificate, key and password (the router's: "router")."""
    package = "common.zenoh_configs.secure" if certs is not None else "common.zenoh_configs"
    config = zenoh.Config.from_json5(resources.files(package).joinpath(f"{role}.json5").read_text())
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps([check_endpoint(e, certs is not None) for e in listen]))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps([check_endpoint(e, certs is not None) for e in connect]))
    if certs is not None:
        _apply_credentials(config, role, Path(certs).resolve(), "router" if role == "router" else identity)
    return config


def _apply_credentials(config: zenoh.Config, role: str, certs: Path, identity: str) -> None:
    files = {"ca": certs / "ca.pem", "cert": certs / f"{identity}.pem", "key": certs / f"{identity}.key",
             "password": certs / f"{identity}.password"}
    if role == "router":
        files["users"] = certs / "users.txt"
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise CredentialsError(f"secure profile for {identity!r}: missing {', '.join(missing)} "
                               f"(make them with deploy/zenoh/make_certs.sh {certs})")
    tls = "transport/link/tls"
    config.insert_json5(f"{tls}/root_ca_certificate", json.dumps(str(files["ca"])))
    sides = ("listen", "connect") if role == "router" else ("connect",)
    for side in sides:
        config.insert_json5(f"{tls}/{side}_certificate", json.dumps(str(files["cert"])))
        config.insert_json5(f"{tls}/{side}_private_key", json.dumps(str(files["key"])))
    login = {"user": identity, "password": files["password"].read_text().strip()}
    if role == "router":
        login["dictionary_file"] = str(files["users"])
        grant_agents(config, [line.split(":", 1)[0] for line in files["users"].read_text().splitlines() if line])
    config.insert_json5("transport/auth/usrpwd", json.dumps(login))




def grant_agents(config: zenoh.Config, identities: list[str]) -> None:
    """Add to the router's access control one rule, subject and policy per agent identity: `agent-K` may publish
    for UAV K only, an agent host `host-SPEC` for exactly the UAVs of SPEC (keys.identity_of): its own bundle keys,
    stats and tokens (keys.published_by_agent)."""
    acl = "access_control"
    rules, subjects, policies = (json.loads(config.get_json(f"{acl}/{part}")) for part in
                                 ("rules", "subjects", "policies"))
    everyone = next(p for p in policies if p["id"] == "everyone")
    for name in identities:
        uavs = keys.uavs_of_identity(name, MAX_GRANTED_UAV)
        if uavs is None:
            continue
        rules.append({"id": name, "permission": "allow", "flows": ["ingress"], "messages": ["put", "liveliness_token"],
                      "key_exprs": keys.published_by_agent(uavs)})
        subjects.append({"id": name, "cert_common_names": [name], "usernames": [name]})
        policies.append({"id": name, "rules": [name], "subjects": [name]})
        everyone["subjects"].append(name)
    for part, value in (("rules", rules), ("subjects", subjects), ("policies", policies)):
        config.insert_json5(f"{acl}/{part}", json.dumps(value))


MAX_GRANTED_UAV = 1_000_000
