"""Typed exceptions for users of lonplan.

Every error a user can cause (a bad file, a malformed map, a NaN state, a corrupt checkpoint)
surfaces as one of these, with a message that names the file, element or field at fault.
"""

from __future__ import annotations


class LonplanError(Exception):
    """Base class of every error lonplan raises on purpose."""


class DataFormatError(LonplanError):
    """A source file or folder is missing, unreadable, or not in the expected layout."""


class MapError(LonplanError):
    """A lane map is malformed: a bad lane, a duplicate id, a dangling reference."""


class SceneError(LonplanError):
    """A scene or track is malformed: NaN or infinite states, mismatched shapes, unknown ids."""


class ConfigError(LonplanError):
    """A configuration value is out of range."""


class CheckpointError(LonplanError):
    """A model checkpoint is corrupt, of another format version, or does not match the model."""


class MapWarning(UserWarning):
    """A map was usable after a repair (dangling references dropped, a lane skipped)."""


class SceneWarning(UserWarning):
    """A scene was usable after a repair, or an actor could not be served (no lane near it)."""


class SimulationError(LonplanError):
    """A simulator (SUMO) is missing or one of its runs failed; the message has its stderr."""
