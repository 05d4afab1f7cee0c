"""User-facing errors: one line naming the input and the fix. The CLI prints them without a traceback."""


class GfvlaError(Exception):
    """An error the user caused and can fix; its message is one line naming the input and the fix."""


class TracksError(GfvlaError):
    """A tracks file that the engine refuses to read."""


class ConfigError(GfvlaError):
    """A configuration value or file that is not valid."""


def print_uncaught_user_errors_in_one_line() -> None:
    """Make a GfvlaError that reaches the top of a program print as its one line (no traceback), exit status 1.

    For programs gfvla does not own: LeRobot's commands (`lerobot-train`, `lerobot-eval`) import the plugins, and a
    plugin's error (a plan too long for the model, a dataset at the wrong rate) would otherwise end a page of
    traceback. Every other exception keeps the hook that was there before."""
    import sys
    from pathlib import Path

    previous = sys.excepthook
    if getattr(previous, "prints_gfvla_errors", False):
        return

    def hook(kind, exc, tb):
        if issubclass(kind, GfvlaError):
            print(f"{Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)
        else:
            previous(kind, exc, tb)

    hook.prints_gfvla_errors = True
    sys.excepthook = hook
