"""The deployment file of a mission across machines: what it resolves to, what each machine's `prl up` is given,
and every way a broken file is refused before anything starts (naming the file and the field)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from prl.mission.deployment import DeploymentError, load_deployment, machine_options, plan_data
from prl.mission.options import UpOptions

GOOD = """run = "big1"
spread = ["b", "c"]

[machines.a]
listen = "tcp/10.0.0.1:7447"
runs = ["world", "recorder"]
uavs = "1-100"
agents_per_process = 50
labels = ["head"]

[machines.b]
listen = "tcp/10.0.0.2:7447"

[machines.c]
listen = "tcp/10.0.0.3:7447"
links = ["a", "b"]
"""


def written(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "deploy.toml"
    path.write_text(text)
    return path


def test_a_file_resolves_every_machines_part_and_the_spread_shares_the_rest(tmp_path):
    d = load_deployment(written(tmp_path, GOOD), 300)
    assert d.run == "big1" and list(d.machines) == ["a", "b", "c"]
    assert (d.part("a").uavs, d.part("b").uavs, d.part("c").uavs) == (
        tuple(range(1, 101)), tuple(range(101, 201)), tuple(range(201, 301)))
    assert d.part("b").links == ("a",) and d.part("a").links == () and d.part("c").links == ("a", "b")
    assert d.link_endpoints("c") == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    odd = load_deployment(written(tmp_path, GOOD), 301)      # 201 left over two machines: the first one longer
    assert (len(odd.part("b").uavs), len(odd.part("c").uavs)) == (101, 100)


def test_the_fingerprint_is_of_the_resolved_parts_not_of_the_text(tmp_path):
    d = load_deployment(written(tmp_path, GOOD), 300)
    again = load_deployment(written(tmp_path, "# the same, written otherwise\n" + GOOD.replace('"1-100"', '"1-50,51-100"')),
                            300)
    moved = load_deployment(written(tmp_path, GOOD.replace('"1-100"', '"1-99"')), 300)
    assert d.fingerprint == again.fingerprint != moved.fingerprint
    assert json.loads(json.dumps(d.describe()))["machines"]["b"]["uavs"] == "101-200"


def test_each_machine_is_given_its_router_links_uavs_and_roles(tmp_path):
    d = load_deployment(written(tmp_path, GOOD), 300)
    base = UpOptions(scenario_spec="team300", overrides={}, out=tmp_path / "out", run="other", listen=None,
                     connect=None, agents=[], start_world=True)
    a, c = machine_options(base, d, "a"), machine_options(base, d, "c")
    assert (a.run, a.listen, a.link, a.start_world, a.record, a.agents_per_process) == (
        "big1", "tcp/10.0.0.1:7447", [], True, True, 50)
    assert (c.listen, c.link, c.start_world, c.record, c.agents) == (
        "tcp/10.0.0.3:7447", ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"], False, False, list(range(201, 301)))
    assert c.deployment is not None and c.deployment["machine"] == "c"
    from common.config import load_scenario
    data = plan_data(load_scenario("team300"), c)
    assert data["router"] == {"listen": "tcp/10.0.0.3:7447", "links": ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"],
                              "starts": True}
    assert [p["name"] for p in data["processes"]][0] == "router" and "world" not in [p["name"] for p in data["processes"]]


@pytest.mark.parametrize("change, refusal", [
    (('listen = "tcp/10.0.0.2:7447"', 'lisen = "tcp/10.0.0.2:7447"'), "machines.b.lisen: unknown field (known: listen"),
    (('uavs = "1-100"', 'uavs = "1-100"\nuav = "3"'), "machines.a.uav: unknown field"),
    (('spread = ["b", "c"]', 'spread = ["b", "d"]'), "spread: 'd' is not a machine (machines: a, b, c)"),
    (('links = ["a", "b"]', 'links = ["a", "x"]'), "machines.c.links: 'x' is not another machine"),
    (('links = ["a", "b"]', 'links = ["c"]'), "machines.c.links: 'c' is not another machine"),
    (('spread = ["b", "c"]', 'spread = []'), "machines: UAVs 101-300 are carried by no machine"),
    (('[machines.b]\n', '[machines.b]\nuavs = "100-120"\n'), "machines.b.uavs: UAV 100 is carried by machine a too"),
    (('uavs = "1-100"', 'uavs = "1-400"'), "machines.a.uavs: uavs 1-400: 1-400 is not within the scenario's UAVs"),
    (('listen = "tcp/10.0.0.3:7447"', 'listen = "10.0.0.3"'), "machines.c.listen: endpoint '10.0.0.3'"),
    (('runs = ["world", "recorder"]', 'runs = ["world", "pilot"]'), "machines.a.runs[1]: not an allowed value"),
    (('runs = ["world", "recorder"]', 'runs = ["recorder"]'), "runs: exactly one machine runs the world, here 0"),
    (('agents_per_process = 50', 'agents_per_process = 0'), "machines.a.agents_per_process: expected int >= 1"),
    (('run = "big1"', 'run = "big/1"'), "run: run id 'big/1'"),
    (('[machines.c]', '[machines."c d"]'), "machines.c d: a machine's name is 1-64 letters"),
])
def test_a_broken_file_is_refused_naming_the_file_and_the_field(tmp_path, change, refusal):
    path = written(tmp_path, GOOD.replace(*change))
    with pytest.raises(DeploymentError) as caught:
        load_deployment(path, 300)
    assert str(caught.value).startswith(f"{path}: ") and refusal in str(caught.value), str(caught.value)


def test_an_unknown_machine_and_a_file_that_is_not_toml_are_refused(tmp_path):
    with pytest.raises(DeploymentError, match=r"no machine 'z' \(machines: a, b, c\)"):
        load_deployment(written(tmp_path, GOOD), 300).part("z")
    with pytest.raises(DeploymentError, match="not TOML"):
        load_deployment(written(tmp_path, "run = \n"), 300)
    with pytest.raises(DeploymentError, match="cannot read the deployment file"):
        load_deployment(tmp_path / "missing.toml", 300)


def test_the_shipped_example_deployment_loads():
    """deploy/deployments/three-machines.toml, which MULTI_MACHINE.md shows, is a valid file."""
    path = Path(__file__).resolve().parents[2] / "deploy" / "deployments" / "three-machines.toml"
    d = load_deployment(path, 300)
    assert d.part("a").runs == ("world", "recorder") and len(d.part("b").uavs) == len(d.part("c").uavs) == 150
