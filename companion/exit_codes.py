"""Process exit statuses of the `companion` commands, apart from a flight's own ending.

How a flight ended (10-17: interrupted, pre-flight failed, rejected, link lost, ...) is
:class:`companion.offboard.runner.ExitStatus`; ``companion fly`` exits with its
``exit_code``.  The statuses below are those of the commands themselves.
"""

EXIT_OK = 0
EXIT_REQUIREMENTS_FAILED = 1     # flown (or simulated), but a requirement check failed
EXIT_USAGE = 2                   # bad command line, missing file
EXIT_MISSION_ERROR = 3           # the mission (or another input) was refused before any I/O
