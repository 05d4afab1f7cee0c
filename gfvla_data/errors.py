"""User-facing errors: one line naming the input and the fix. The CLI prints them without a traceback."""


class GfvlaError(Exception):
    """An error the user caused and can fix; its message is one line naming the input and the fix."""


class TracksError(GfvlaError):
    """A tracks file that the engine refuses to read."""


class ConfigError(GfvlaError):
    """A configuration value or file that is not valid."""
