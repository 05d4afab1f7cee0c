"""Errors of the converters: one line naming the source file (or recipe) and the fix."""

from gfvla_data.errors import ConfigError, GfvlaError


class ConversionError(GfvlaError):
    """A source recording that a converter refuses to read."""


class TopicMapError(ConfigError):
    """A topic map (trial recipe) that is not valid."""
