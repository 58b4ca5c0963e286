"""The package's exception hierarchy: every error raised on purpose derives from VtolftError.

Messages say what was wrong and what to do about it.
"""


class VtolftError(Exception):
    """Root of all vtolft_ros errors."""


class ConfigError(VtolftError):
    """A parameter file or scenario is malformed, has unknown keys, wrong types or bad values."""


class ConditionError(ConfigError):
    """Parameters violate a condition of the paper (Proposition 1, Hurwitz (43)/(45), discrete stability)."""


class BagError(VtolftError):
    """A bag cannot be written or read (not a bag, truncated, missing topics)."""


class RunError(VtolftError):
    """A closed-loop run failed: a node died, the loop stalled, or the run was interrupted."""
