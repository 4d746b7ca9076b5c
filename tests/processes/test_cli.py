"""Subprocess smoke tests of the real `prl` command: the files each command writes, and bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from common import provenance

BIN = Path(sys.executable).parent
PRL = [shutil.which("prl", path=str(BIN))] if shutil.which("prl", path=str(BIN)) else [sys.executable, "-m", "prl.cli"]


def prl(*args, cwd=None, check=True):
    result = subprocess.run([*PRL, *args], capture_output=True, text=True, cwd=cwd, timeout=300)
    if check and result.returncode != 0:
        pytest.fail(f"prl {' '.join(args)} exited {result.returncode}:\n{result.stdout}\n{result.stderr}")
    return result


def test_train_writes_summary_metrics_checkpoints_and_plots(tmp_path):
    out = tmp_path / "train"
    prl("train", "--seed", "4", "--lambda", "0.5", "--steps", "120", "--set", "run.test_steps=40", "--out", str(out))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 4 and summary["lambda"] == 0.5 and summary["train_steps"] == 120
    assert summary["avg_reward_train"] > 0 and summary["avg_reward_test"] > 0
    machine = summary["machine"]      # the provenance of the last bits: CPU and numpy's SIMD kernels
    assert machine["cpu"] == provenance.cpu_model() and machine["numpy_simd_dispatched"] == \
        provenance.numpy_simd()["dispatched"] and machine["numpy"]
    assert set(summary["q"]) == {"1", "2", "3"} and all(len(v["sensor"]) == len(v["motion"]) == 4
                                                        for v in summary["q"].values())
    lines = (out / "metrics.csv").read_text().splitlines()
    assert len(lines) == 1 + 120 + 40
    ckpt = json.loads((out / "checkpoints" / "uav-2.ckpt.json").read_text())
    assert ckpt["q_motion"] == summary["q"]["2"]["motion"] and ckpt["step"] == 120
    for png in ("reward.png", "fig2_arena.png", "fig3_sensor_q.png", "fig4_motion_q.png"):
        assert (out / png).stat().st_size > 1000


def test_calibrate_writes_labels_and_firing_shares(tmp_path):
    out = tmp_path / "cal.json"
    result = prl("calibrate", "--set", "model.calibration_steps=60", "--set", "model.calibration_runs=4",
                 "--out", str(out))
    data = json.loads(out.read_text())
    assert set(data["labels"]) == {"motion", "sensor"}
    assert all(abs(sum(v) - 1) < 1e-9 for v in data["firing_share"].values())
    assert "cumulative firing share" in result.stdout


def test_tiny_table1(tmp_path):
    out = tmp_path / "t1"
    prl("experiment", "table1", "--runs", "2", "--set", "run.train_steps=100", "--jobs", "2", "--set",
        "run.test_steps=50", "--out", str(out))
    table = json.loads((out / "table1.json").read_text())
    assert table["runs"] == 2 and table["steps"] == 100 and table["test_steps"] == 50 and len(table["before"]) == 2
    assert set(table["after"]) == {"0", "0.5", "0.9"} and all(len(v) == 2 for v in table["after"].values())
    assert table["paper"] == {"before": 1.1, "after": {"0": 2.55, "0.5": 2.52, "0.9": 2.25}}
    assert "after learning, λ = 0.9" in (out / "table1.md").read_text()
    assert len((out / "table1.csv").read_text().splitlines()) == 5
    for png in ("fig2_arena.png", "fig3_sensor_q_lambda0.png", "fig4_motion_q_lambda0.9.png", "learning_curve.png"):
        assert (out / png).stat().st_size > 1000


def test_tiny_baselines_random_equals_table1s_before_column_on_the_same_seeds(tmp_path):
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.metrics import run_means
    from prl.experiments.runner import evaluate

    out = tmp_path / "bl"
    prl("experiment", "baselines", "team10", "--runs", "3", "--seed", "5", "--steps", "60", "--set",
        "run.test_steps=40", "--jobs", "2", "--out", str(out))
    data = json.loads((out / "baselines.json").read_text())
    assert data["runs"] == 3 and list(data["policies"]) == ["random", "greedy", "oracle", "learned λ=0",
                                                            "learned λ=0.5", "learned λ=0.9"]
    assert all(len(v) == 3 for p in data["policies"].values() for v in p.values())
    scenario = load_scenario("team10", {"run.test_steps": 40})
    before = run_means(evaluate(scenario, load_labels(scenario), [5, 6, 7], None, None, 40))
    assert data["policies"]["random"]["reward"] == before.tolist()        # Table 1's "before learning" column
    assert "| oracle |" in (out / "baselines.md").read_text()
    assert len((out / "baselines.csv").read_text().splitlines()) == 7
    assert (out / "baselines.png").stat().st_size > 1000


def test_broken_scenario_exits_2_with_a_clear_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[learning]\nalpha = 'fast'\n")
    result = prl("train", str(bad), check=False)
    assert result.returncode == 2
    assert f"{bad}: learning.alpha: expected float, got str 'fast'" in result.stderr
    assert "Traceback" not in result.stderr
    missing = prl("calibrate", str(tmp_path / "missing.toml"), check=False)
    assert missing.returncode == 2 and "not found" in missing.stderr
    override = prl("train", "--set", "world.n_uavs=0", check=False)
    assert override.returncode == 2 and "world.n_uavs: expected int >= 1, got 0" in override.stderr


def test_messages_prints_the_contract_from_the_code():
    from common.keys import TOPICS
    from common.messages import MESSAGE_TYPES
    out = prl("messages").stdout
    assert all("/".join(t.pattern) in out for t in TOPICS)
    assert all(f"{cls.TYPE}:" in out and all(name in out for name in cls.own_specs()) for cls in MESSAGE_TYPES)


def test_scenario_listing_and_show():
    assert "paper" in prl("scenarios").stdout
    shown = prl("scenario", "show", "paper").stdout
    assert "[learning]" in shown and "alpha = 0.75" in shown
    missing = prl("scenario", "show", "nosuch", check=False)
    assert missing.returncode == 2 and "nosuch" in missing.stderr and "paper, paper-peers, paper-tuned, team10" in missing.stderr
    assert "Traceback" not in missing.stderr


@pytest.mark.parametrize("args, message", [
    (["experiment", "table1", "--steps", "10", "--set", "run.train_steps=20"],
     "run.train_steps: --set run.train_steps=20 and --steps 10 disagree"),
    (["train", "--seed", "1", "--set", "seed=2"], "run.seed: --set seed=2 and --seed 1 disagree"),
    (["experiment", "table1", "--set", "learning.td_lambda=0.5"],
     "learning.td_lambda: `prl experiment table1` cannot honour this field"),
    (["train", "--set", "run.clock=\"lockstep\""], "run.clock: `prl train` cannot honour this field"),
    (["calibrate", "--set", "learning.alpha=0.5"], "learning.alpha: `prl calibrate` cannot honour this field"),
    (["bench", "core", "--set", "run.train_steps=5"], "run.train_steps: `prl bench core` cannot honour"),
    (["bench", "bundle", "paper", "--uavs", "4"], "--uavs 4: paper has 3 UAVs"),
    (["up", "--policy", "3=nosuch.mod:Policy", "--dry-run"], "policy nosuch.mod:Policy: cannot import it"),
    (["up", "--policy", "greedy", "--policy-state", "s.json", "--dry-run"], "flies 0 outside policies"),
    (["agent", "--uav", "3", "--policy", "3=greedy", "--checkpoint-dir", "ck"], "writes no checkpoint"),
    (["up", "--set", "model.calibration_high_pct=99"],
     "model.calibration_high_pct: `prl up`, `prl world`, `prl agent` and `prl record` cannot honour"),
])
def test_an_override_a_command_cannot_honour_or_given_twice_exits_2(args, message):
    result = prl(*args, check=False)
    assert result.returncode == 2 and message in result.stderr, result.stderr


def test_broken_calibration_and_checkpoint_files_exit_2_naming_the_file(tmp_path):
    cal = tmp_path / "broken.calibration.json"
    cal.write_text('{"labels": {"motion": {"x1": {"a": "low"}}}}')
    result = prl("train", "--set", f"model.calibration_file={cal}", "--steps", "5", check=False)
    assert result.returncode == 2 and str(cal) in result.stderr and "malformed calibration" in result.stderr
    ckpt = tmp_path / "uav-1.ckpt.json"
    ckpt.write_text('{"format": "prl-checkpoint", "version": 1, "uav": 1, "q_motion": [1, 2]}')
    from tests.support.cluster import free_endpoint
    result = prl("agent", "--uav", "1", "--checkpoint", str(ckpt), "--connect", free_endpoint(), check=False)
    assert result.returncode == 2 and str(ckpt) in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("args, message", [
    (["--uav", "0-3"], "is not within the scenario's UAVs 1..3"),
    (["--uav", "1,x"], "expected UAV ids like 3, 1-100 or 1,4,7-9"),
    (["--uav", "1-2", "--checkpoint", "a.json"], "give --checkpoint-dir"),
])
def test_a_bad_agent_host_spec_exits_2(args, message):
    result = subprocess.run([*PRL, "agent", *args, "--connect", "tcp/127.0.0.1:1"], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2 and message in result.stderr, result.stderr


def test_up_dry_run_prints_the_plan_and_starts_nothing(tmp_path):
    out = tmp_path / "mission"
    result = prl("up", "team10", "--agents-per-process", "5", "--clock", "lockstep", "--run", "dry", "--out", str(out),
                 "--record-to", str(tmp_path / "rec"), "--dry-run")
    lines = result.stdout.splitlines()
    assert lines[0] == "prl up --dry-run: nothing is started"
    procs = {line.split(":")[0].strip(): line for line in lines if line.startswith("  ")}
    assert list(procs) == ["router", "recorder", "world", "host-1-5", "host-6-10"]
    assert "--uav 6-10" in procs["host-6-10"] and "--run dry" in procs["world"]
    assert f"--out {tmp_path / 'rec'}" in procs["recorder"] and "run.clock=\"lockstep\"" in procs["world"]
    assert f"output: {out}" in result.stdout
    assert not out.exists() and not (tmp_path / "rec").exists()     # nothing was created, let alone started
    connected = prl("up", "paper", "--no-world", "--agents", "2", "--connect", "tcp/127.0.0.1:7999", "--run", "dry",
                    "--out", str(out), "--dry-run").stdout
    assert "uses the running router tcp/127.0.0.1:7999" in connected and "  agent-2:" in connected
    assert "  router:" not in connected and "  world:" not in connected and "  recorder:" not in connected


def test_up_with_a_deployment_file_plans_every_machine_and_refuses_what_does_not_fit(tmp_path):
    """`--deploy FILE --dry-run --json`: every machine's router, links and processes, the run and the deployment's
    fingerprint on every process; a machine the file does not name, a flag the file gives and a broken file exit 2
    before anything starts."""
    example = Path(__file__).resolve().parents[2] / "deploy" / "deployments" / "three-machines.toml"
    out = tmp_path / "mission"
    plan = json.loads(prl("up", "team30", "--deploy", str(example), "--out", str(out), "--dry-run", "--json").stdout)
    machines = plan["machines"]
    assert list(machines) == ["a", "b", "c"] and not out.exists()
    assert machines["b"]["router"] == {"listen": "tcp/10.0.0.2:7447", "links": ["tcp/10.0.0.1:7447"], "starts": True}
    assert [p["name"] for p in machines["a"]["processes"]] == ["router", "recorder", "world"]
    assert [p["name"] for p in machines["c"]["processes"]][1:] == ["host-16-23", "host-24-30"]
    fingerprint = plan["deployment"]["fingerprint"]
    assert all(f'run.deployment="{fingerprint}"' in " ".join(p["argv"]) and "mission1" in p["argv"]
               for m in machines.values() for p in m["processes"][1:])
    for args, message in [(["--machine", "z"], "no machine 'z' (machines: a, b, c)"),
                          (["--machine", "b", "--agents", "1"], "--agents come from the file"),
                          (["--machine", "b", "--run", "other"], "runs 'mission1'"),
                          ([], "name this machine's part with --machine NAME")]:
        refused = subprocess.run([*PRL, "up", "team30", "--deploy", str(example), *args], capture_output=True,
                                 text=True, timeout=60)
        assert refused.returncode == 2 and message in refused.stderr, (args, refused.stderr)
    broken = tmp_path / "broken.toml"
    broken.write_text(example.read_text().replace('runs = ["world", "recorder"]', 'runs = ["wrold"]'))
    refused = subprocess.run([*PRL, "up", "team30", "--deploy", str(broken), "--machine", "a"], capture_output=True,
                             text=True, timeout=60)
    assert refused.returncode == 2 and f"{broken}: machines.a.runs[0]: not an allowed value" in refused.stderr


def test_a_node_process_runs_with_the_nodes_gc_thresholds():
    """Every node (`_node_main`) sets the thresholds that BENCHMARKS.md measured, before its body runs (in a
    process of its own: a node's main also takes over SIGINT and SIGTERM)."""
    from prl.runtime.lifecycle import GC_THRESHOLDS
    code = ("import gc; from prl.cli.mission import _node_main; "
            "print(_node_main('test', lambda stop, log: list(gc.get_threshold())))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == str(list(GC_THRESHOLDS)), out
