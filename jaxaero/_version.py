"""The package version (kept apart so low-level modules can name it without importing the package)."""

__version__ = "0.1.0"
