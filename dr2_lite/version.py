"""The package version, in a module of its own so that the package's modules can read it without importing
``dr2_lite/__init__`` (which imports them)."""
__version__ = "0.1.0"
