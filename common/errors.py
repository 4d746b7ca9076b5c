"""One error hierarchy for the whole project: the CLI turns a PrlError into a clear message."""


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
