"""Errors a user can cause. The CLI prints these as one line and exits with code 2."""

from __future__ import annotations


class VgpaError(Exception):
    """Bad input from the user: a file, a value, an id. Shown as one line, exit code 2."""


class ConfigError(VgpaError):
    """A configuration value is unknown, of the wrong type or out of range."""


class ScenarioError(VgpaError):
    """A scenario file is missing or malformed; the message names the file and the field."""


class NotFoundError(VgpaError):
    """An id (run, evaluation, scenario) that does not exist."""
