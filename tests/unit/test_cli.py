"""The command line's pure parts: UAV lists, ranges and identities, how `prl up` groups a team into processes, and
the exit codes, documented once."""

from pathlib import Path

import pytest


def test_uav_lists_ranges_and_identities():
    from common.keys import KeyExpressionError, identity_of, parse_uav_ids, uav_spec, uavs_of_identity

    assert parse_uav_ids("3", 10) == [3] and parse_uav_ids("1,4,7-9", 10) == [1, 4, 7, 8, 9]
    assert parse_uav_ids("2-4,3", 10) == [2, 3, 4]
    for bad in ("0", "11", "5-2", "a", "1-", ""):
        with pytest.raises(KeyExpressionError):
            parse_uav_ids(bad, 10)
    assert uav_spec([1, 4, 7, 8, 9]) == "1,4,7-9" and identity_of([1, 4, 7, 8, 9]) == "host-1_4_7-9"
    assert identity_of([5]) == "agent-5" and uavs_of_identity("host-1_4_7-9", 10) == [1, 4, 7, 8, 9]
    assert uavs_of_identity("world", 10) is None and uavs_of_identity("host-x", 10) is None
    assert uavs_of_identity("agent-1-3", 10) is None and uavs_of_identity("host-5", 10) is None


def test_prl_up_picks_one_process_per_uav_for_small_teams_and_a_host_per_core_for_large_ones():
    from prl.mission.plan import agent_groups, default_per_process

    assert default_per_process(3, cores=2) == 1 and default_per_process(10, cores=2) == 1
    assert default_per_process(30, cores=2) == 15 and default_per_process(300, cores=8) == 38
    assert agent_groups(list(range(1, 11)), 4) == {"host-1-4": [1, 2, 3, 4], "host-5-8": [5, 6, 7, 8],
                                                   "host-9-10": [9, 10]}
    assert agent_groups([1, 2], 1) == {"agent-1": [1], "agent-2": [2]}


def test_the_exit_codes_are_documented_once_as_prl_help_prints_them():

    from common.errors import EXIT_MEANINGS, ExitCode
    from prl.cli import build_parser

    table = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()
    rows = dict(line.strip("|").split(" | ", 1) for line in table.splitlines() if line[:3] in ("| 0", "| 1", "| 2",
                "| 3", "| 4", "| 5"))
    assert {int(code): meaning.strip(" |") for code, meaning in rows.items()} == {c.value: EXIT_MEANINGS[c] for c in ExitCode}
    assert set(EXIT_MEANINGS) == set(ExitCode) and ExitCode.table() in build_parser().format_help()
