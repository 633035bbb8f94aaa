"""The package's version (the root package re-exports it; modules read it from here, so that
reading it does not import what the root imports)."""

__version__ = "0.1.0"
