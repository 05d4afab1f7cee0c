"""What the console shows: gfvla's progress, results and warnings, not the native libraries' own log lines.

FFmpeg (through PyAV) prints encoder statistics at INFO level once LeRobot restores its default log callback
after an encode, and x265 prints its banner and summary itself. By default gfvla's writers (told through
`GFVLA_NATIVE_LOG_LEVEL`, read where the encoders are configured) keep FFmpeg to errors and ask x265 for
errors only; `gfvla --verbose` leaves both at the libraries' defaults.
"""

from __future__ import annotations

import os

NATIVE_LOG_LEVEL_ENV = "GFVLA_NATIVE_LOG_LEVEL"


def configure_native_logs(verbose: bool) -> None:
    """Tell gfvla's encoders (in this process and the processes it starts) which native log level to use; the
    writers apply it when they open their encoders, so commands that encode nothing load no FFmpeg library."""
    os.environ[NATIVE_LOG_LEVEL_ENV] = "info" if verbose else "error"
