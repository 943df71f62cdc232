"""The toolkit's version, recorded in every dataset and run folder; below every module that records it."""

__version__ = "0.1.0"
