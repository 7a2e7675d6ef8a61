"""Command-line entry points (``poe-simulate``, ``poe-train``, ``poe-eval``, ``poe-collect``, ``poe-live``).

Only these modules configure logging; the library logs through ``logging.getLogger(__name__)``.
"""
