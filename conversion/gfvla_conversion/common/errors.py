"""Errors of the converters: one line naming the source file (or recipe) and the fix."""

from gfvla_data.errors import ConfigError, GfvlaError


class ConversionError(GfvlaError):
    """A source recording that a converter refuses to read."""


class TopicMapError(ConfigError):
    """A topic map (trial recipe) that is not valid."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message ("no detail" without one)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else "no detail"


def exception_line(exc: BaseException) -> str:
    """The first line of an exception's message led by its type's name (the name alone without a message)."""
    return f"{type(exc).__name__}: {first_line(exc)}" if str(exc).strip() else type(exc).__name__


def one_line(exc: BaseException) -> str:
    """An error as one line for a report row: a GfvlaError's first line; anything else is a bug, said so, with
    the file and line it came from."""
    import traceback
    from pathlib import Path

    if isinstance(exc, GfvlaError):
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    tb = traceback.extract_tb(exc.__traceback__)
    at = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    first = str(exc).splitlines()[0] if str(exc) else ""
    return f"internal error {type(exc).__name__}: {first}{at} (please report it)"


def naming(path: str, message: str) -> str:
    """`message` led by the source's path, once (readers' errors usually name it already)."""
    return message if message.startswith(str(path)) else f"{path}: {message}"


class WriteFailure(GfvlaError):
    """Writing a good source's episode failed (not the source's fault): the run stops, --resume continues it."""

    def __init__(self, source: str, exc: BaseException | None = None, message: str | None = None):
        super().__init__(
            message
            or f"{source}: writing its episode failed with {one_line(exc)}; the run "
            "stopped and kept its state: rerun the same command with --resume"
        )

    def __reduce__(self):  # crosses process boundaries (the ranks child hands its error to the parent)
        return type(self), ("", None, str(self))
