"""The supervisor's summary of a finished mission: summary.json (the contract `prl train` writes too) from the
world's result and every UAV's final Learning message, and the lines printed at the end."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.config import Scenario
from common.messages import Learning
from common.summary import summary_dict
from world.attendance import describe

UAVS_SHOWN = 10


def write(scenario: Scenario, run: str, out: Path, finals: dict[int, Learning], with_world: bool,
          incomplete: list[str], policies: dict[int, str], policy_errors: dict[int, int],
          deployment: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write out/summary.json: the world's averages (where it ran; None elsewhere), the q-values of `finals`
    (UAV id -> its last Learning message: the fuzzy learners'), each UAV's policy and how many of its decisions the
    policy failed (`policy_errors`), and whether the result is complete: `uavs` (per UAV: cycles decided, loss
    episodes; where the world ran) and `incomplete` (why not, beside the reasons given); `deployment`: the machines
    of a mission across machines (`prl up --deploy`)."""
    r = scenario.run
    reasons = list(incomplete)
    if with_world:
        result = json.loads((out / "world-result.json").read_text())
        averages = result["avg_reward_train"], result["avg_reward_test"]
        if not result.get("complete", False):
            reasons.append(describe(result.get("uavs", {})))
    else:
        averages = float("nan"), float("nan")
    ids = sorted(finals)
    summary = summary_dict(r.seed, scenario.learning.td_lambda, r.train_steps, *averages,
                           [finals[k].q_motion for k in ids], [finals[k].q_sensor for k in ids], scenario=scenario.name,
                           runner="distributed", clock=r.clock, run=run, test_steps=r.test_steps,
                           fingerprint=scenario.fingerprint)
    summary["q"] = {str(k): v for k, v in zip(ids, summary["q"].values())}
    summary["complete"], summary["incomplete"] = not reasons, reasons
    summary["policies"] = {str(k): name for k, name in sorted(policies.items())}
    summary["policy_errors"] = {str(k): int(n) for k, n in sorted(policy_errors.items())}
    if deployment is not None:
        summary["deployment"] = deployment
    if with_world:
        summary["world_machine"] = result.get("machine")
        summary["uavs"] = result.get("uavs", {})
    else:     # the team's averages are the world's, on its machine
        summary["avg_reward_train"] = summary["avg_reward_test"] = None
    save(summary, out)
    return summary


def save(summary: dict[str, Any], out: Path) -> None:
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def add_recording(summary: dict[str, Any], missing: dict[str, int] | None, out: Path) -> None:
    """Add the recording's losses per channel (None: they cannot be counted) and save again."""
    summary["recording"] = {"counted": missing is not None, "missing": missing or {}}
    if missing is None:
        summary["complete"] = False
        summary["incomplete"].append("the recording could not be counted (its recorder could not write)")
    elif missing:
        summary["complete"] = False
        summary["incomplete"].append(f"the recording lacks {sum(missing.values())} messages on {len(missing)} "
                                     f"channels")
    save(summary, out)


def show(summary: dict[str, Any], out: Path, with_world: bool, recordings: list[Path]) -> None:
    have = [int(k) for k in summary["q"]]
    if not summary["complete"]:
        print("mission INCOMPLETE: " + "; ".join(summary["incomplete"]))
    if with_world:
        print(f"mission done{'' if summary['complete'] else ' (incomplete)'}: average reward training "
              f"{summary['avg_reward_train']:.4f}, test {summary['avg_reward_test']:.4f}")
    elif have:
        print(f"mission done: UAVs {', '.join(map(str, have))} on this machine (the team's averages, and who was "
              f"lost when, are in the world machine's summary.json)")
    failing = {k: n for k, n in summary.get("policy_errors", {}).items() if n}
    if failing:
        print("policy errors (decisions held still or aimed at nothing): " + ", ".join(
            f"UAV {k} {n}" for k, n in list(failing.items())[:UAVS_SHOWN]) + (" ..." if len(failing) > UAVS_SHOWN else ""))
    for k in have[:UAVS_SHOWN]:
        q = summary["q"][str(k)]
        print(f"  UAV {k}: sensor q {[round(x, 4) for x in q['sensor']]}, motion q {[round(x, 4) for x in q['motion']]}")
    if len(have) > UAVS_SHOWN:
        print(f"  ... and {len(have) - UAVS_SHOWN} more UAVs (every one in summary.json)")
    print(f"wrote {out}/summary.json, checkpoints in {out}/checkpoints, process logs in {out}/logs")
    for path in recordings:
        print(f"recording: {path} (open it in Foxglove; `prl inspect {path}`)")
