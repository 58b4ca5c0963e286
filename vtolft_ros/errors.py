# SPDX-License-Identifier: Apache-2.0
"""The package's exception hierarchy: every error raised on purpose derives from VtolftError.

Messages say what was wrong and what to do about it.
"""


#: exit statuses of the ``vtolft`` command (README "What happens when"): 0 completed, 2 error (bad
#: input, a process died, the loop stalled), 3 the vehicle crashed or left the flight envelope (the run
#: itself completed: summary and bag are written), 5 realtime could not keep up with the wall clock,
#: 130 / 143 stopped by SIGINT / SIGTERM
EXIT_ERROR = 2
EXIT_CRASHED = 3
EXIT_CANNOT_KEEP_UP = 5

#: exit status of a loop node (not of ``vtolft``) that stopped before its reliable subscribers (the recorder)
#: acknowledged everything it published: the bag lacks its last messages (``vtolft run`` says so)
NODE_EXIT_NOT_ACKNOWLEDGED = 6


class VtolftError(Exception):
    """Root of all vtolft_ros errors. ``exit_code``: the ``vtolft`` exit status it maps to."""

    exit_code = EXIT_ERROR


class ConfigError(VtolftError):
    """A parameter file or scenario is malformed, has unknown keys, wrong types or bad values."""


class ConditionError(ConfigError):
    """Parameters violate a condition of the paper (Proposition 1, Hurwitz (43)/(45), discrete stability)."""


class BagError(VtolftError):
    """A bag cannot be written or read (not a bag, truncated, missing topics)."""


class RunError(VtolftError):
    """A closed-loop run failed: a node died, the loop stalled, or the run was interrupted."""

    def __init__(self, message: str = "", exit_code: int = EXIT_ERROR):
        super().__init__(message)
        self.exit_code = exit_code
