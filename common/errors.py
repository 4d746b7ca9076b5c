"""One error hierarchy for the whole project: the CLI turns a PrlError into a clear message."""

import errno

DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
"""OS errors of a full disk: a node that cannot save a checkpoint for them logs it and goes on learning."""


class PrlError(Exception):
    """Base class of every error the project raises on purpose."""


class ScenarioError(PrlError):
    """A scenario file or override is missing, malformed or out of range."""


class CalibrationError(PrlError):
    """A calibration file is missing or malformed."""


class CheckpointError(PrlError):
    """A checkpoint file is missing, malformed or does not fit the scenario."""


class MismatchError(PrlError):
    """A process, checkpoint or folder that belongs to another mission than the one it was given."""
