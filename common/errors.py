"""One error hierarchy for the whole project: the CLI turns a PrlError into a clear message."""

import errno
from enum import IntEnum

DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EIO)
"""OS errors of a full or failing disk: a node that cannot save a checkpoint for them logs it and goes on."""


class ExitCode(IntEnum):
    """Every exit status of every prl command, each with one meaning, stated once in EXIT_MEANINGS (which `prl --help`
    prints and docs/cli.md copies; a test keeps the two equal)."""

    OK = 0
    FAILED = 1
    BAD_INPUT = 2
    INCOMPLETE = 3
    WRITE_FAILED = 4
    WORLD_LOST = 5
    INTERRUPTED = 130

    @classmethod
    def table(cls) -> str:
        """The codes, one line each, as `prl --help` prints them."""
        return "\n".join(f"  {code.value:>3}  {EXIT_MEANINGS[code]}" for code in cls)


EXIT_MEANINGS = {
    ExitCode.OK: "done: the mission, experiment or command completed",
    ExitCode.FAILED: "a failure while running: an unreachable router, a process that kept crashing, a recording that "
                     "lost part of its file (a supervised process that exits so is restarted)",
    ExitCode.BAD_INPUT: "bad input: a scenario, calibration, checkpoint, folder or argument that is broken or belongs "
                        "to another mission (never restarted)",
    ExitCode.INCOMPLETE: "ran to its end with part of its result missing: a UAV lost or silent for some cycles, a "
                         "recording that lacks messages (its summary or log says what)",
    ExitCode.WRITE_FAILED: "prl record: a write error (disk full, I/O error) stopped the recording",
    ExitCode.WORLD_LOST: "prl agent: heard nothing from its world for run.world_silence_s (not restarted; under prl up "
                         "the mission then ends incomplete, 3)",
    ExitCode.INTERRUPTED: "interrupted by Ctrl-C before it finished (prl sweep keeps its finished cells; prl up only "
                          "before its router session opened: once its mission runs, Ctrl-C stops it in order, exit 0)",
}


class PrlError(Exception):
    """Base class of every error the project raises on purpose; `exit_code` is what the CLI exits with."""

    exit_code = ExitCode.BAD_INPUT


class RuntimeFailure(PrlError):
    """A failure while running (a router that cannot be reached, a process that does not start): exit 1,
    and a supervised process that fails so is restarted."""

    exit_code = ExitCode.FAILED


class ScenarioError(PrlError):
    """A scenario file or override is missing, malformed or out of range."""


class CalibrationError(PrlError):
    """A calibration file is missing or malformed."""


class CheckpointError(PrlError):
    """A checkpoint file is missing, malformed or does not fit the scenario."""


class MismatchError(PrlError):
    """A process, checkpoint or folder that belongs to another mission than the one it was given."""


class WorldLost(PrlError):
    """An agent heard nothing from its world for `run.world_silence_s`: exit 5, not restarted."""

    exit_code = ExitCode.WORLD_LOST
