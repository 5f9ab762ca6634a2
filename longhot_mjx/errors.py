"""Errors raised for bad input: each names the file, field or constraint at fault."""


class LongHotError(Exception):
    """Base class of every user-facing error of the project."""


class ConfigError(LongHotError):
    """A malformed config file or override (names the offending key)."""


class SceneGenerationError(LongHotError):
    """A generator could not produce a valid scene (names the seed and the constraint)."""


class EpisodeError(LongHotError):
    """A malformed or violating episode file (names the episode and the field)."""


class CheckpointError(LongHotError):
    """A corrupt or mismatched checkpoint."""


class OutputError(LongHotError):
    """An output that cannot or must not be written (names the path and the reason)."""
