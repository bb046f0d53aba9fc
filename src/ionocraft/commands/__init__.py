"""One module per CLI command; each defines ``NAME``, ``HELP`` and ``register(subparsers)``."""
