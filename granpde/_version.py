"""granpde's version: one home, read by pyproject.toml and the file writers."""

__version__ = "0.3.0"
