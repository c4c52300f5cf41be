"""The package version, in a module of its own so that modules inside the package (a result
file's metadata, a sweep's cache key) can read it without importing the package root."""

__version__ = "0.2.0"
