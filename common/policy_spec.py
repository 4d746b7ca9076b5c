"""Which policy flies each UAV of a team: the scenario field `run.policies` (and `prl up --policy`).

A spec is `;`-separated items, each `NAME` (every UAV not named elsewhere) or `IDS=NAME` with IDS as `--uav` takes
them (`3`, `1-100`, `1,4,7-9`); UAVs no item names fly `fuzzy`. NAME is `fuzzy` (our learner), `random`, `greedy`, or
`module:Class` (an outside policy class, see common/decision.py). Examples: `greedy`, `1-2=fuzzy;3=greedy`.
"""

from __future__ import annotations

import re

from common.errors import ScenarioError
from common.keys import KeyExpressionError, parse_uav_ids, uav_spec

BUILT_IN = ("fuzzy", "random", "greedy")
OUTSIDE = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")
DEFAULT = "fuzzy"


def team_policies(spec: str, n: int, label: str = "run.policies") -> dict[int, str]:
    """The policy of every UAV 1..n; ScenarioError naming the item that is malformed, unknown or names a UAV twice."""
    by_uav: dict[int, str] = {}
    rest: str | None = None
    for item in (part.strip() for part in spec.split(";")):
        ids, eq, name = item.rpartition("=")
        name = name.strip()
        if name not in BUILT_IN and not OUTSIDE.match(name):
            raise ScenarioError(f"{label}: {item!r}: {name!r} is not a policy (fuzzy, random, greedy or module:Class)")
        if not eq:
            if rest is not None:
                raise ScenarioError(f"{label}: {spec!r}: two policies for the rest of the team ({rest}, {name})")
            rest = name
            continue
        try:
            uavs = parse_uav_ids(ids.strip(), n, label)
        except KeyExpressionError as exc:
            raise ScenarioError(str(exc)) from None
        twice = sorted(set(uavs) & set(by_uav))
        if twice:
            raise ScenarioError(f"{label}: {spec!r}: UAV {uav_spec(twice)} given a policy twice")
        by_uav.update(dict.fromkeys(uavs, name))
    return {k: by_uav.get(k, rest or DEFAULT) for k in range(1, n + 1)}


def check_policy_state(spec: str, n: int, state: object | None) -> None:
    """Refuse a `--policy-state` the team cannot use: none of its UAVs, or two different ones, fly a module:Class."""
    outside = sorted({p for p in team_policies(spec, n).values() if ":" in p})
    if state is not None and len(outside) != 1:
        raise ScenarioError(f"--policy-state {state}: the team flies {len(outside)} outside policies "
                            f"({', '.join(outside) or 'none'}); it loads into exactly one")
