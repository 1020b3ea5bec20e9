"""The package version, read by pyproject.toml (``tool.setuptools.dynamic``) and written into every
run file; a module of its own, so that the run files' writer reads it without importing the package."""

__version__ = "0.1.0"
