"""One error hierarchy for the whole project: the CLI turns a PrlError into a clear message."""

import errno

DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EIO)
"""OS errors of a full or failing disk: a node that cannot save a checkpoint for them logs it and goes on."""


EXIT_BAD_INPUT = 2
"""The exit status of a command given input it refuses: a scenario, calibration, checkpoint, folder or argument
that is broken or belongs to another mission (the supervisor never restarts a process that exits with it)."""


EXIT_INCOMPLETE = 3
"""The exit status of a mission that ran to its end with part of its result missing: a UAV lost or silent for
some cycles, or a recording that lacks messages. Its summary says what is missing."""

EXIT_RECORDING_INCOMPLETE = 3
"""`prl record`: stopped at its drain limit before writing everything."""

EXIT_WRITE_FAILED = 4
"""`prl record`: a write error (disk full, I/O error) stopped the recording."""

EXIT_WORLD_LOST = 5
"""The exit status of an agent that heard nothing from its world for `run.world_silence_s` (the supervisor does
not restart it: its world is gone or unreachable, and the mission on its machine ends incomplete)."""


class PrlError(Exception):
    """Base class of every error the project raises on purpose; `exit_code` is what the CLI exits with."""

    exit_code = EXIT_BAD_INPUT


class RuntimeFailure(PrlError):
    """A failure while running (a router that cannot be reached, a process that does not start): exit 1,
    and a supervised process that fails so is restarted."""

    exit_code = 1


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

    exit_code = EXIT_WORLD_LOST
