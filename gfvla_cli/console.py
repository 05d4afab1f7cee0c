"""What the console shows: gfvla's progress, results and warnings, not the native libraries' own log lines.

FFmpeg (through PyAV) prints encoder statistics at INFO level once LeRobot restores its default log callback after
an encode, and x265 prints its banner and summary itself. By default gfvla's writers (told through
`GFVLA_NATIVE_LOG_LEVEL`, read where the encoders are configured) keep FFmpeg to errors and ask x265 for errors
only; `gfvla --verbose` leaves both at the libraries' defaults.

PEFT warns on import that it will drop support for the Transformers release LeRobot 0.6.1 pins; nothing a user of
gfvla can act on, so it is silenced (`--verbose` shows it).
"""

from __future__ import annotations

import os
import warnings

NATIVE_LOG_LEVEL_ENV = "GFVLA_NATIVE_LOG_LEVEL"


def configure_native_logs(verbose: bool) -> None:
    """Tell gfvla's encoders (in this process and the processes it starts) which native log level to use; the
    writers apply it when they open their encoders, so commands that encode nothing load no FFmpeg library."""
    os.environ[NATIVE_LOG_LEVEL_ENV] = "info" if verbose else "error"
    if not verbose:
        warnings.filterwarnings(
            "ignore", message="Support for Transformers < .* is deprecated in PEFT", category=FutureWarning
        )
