"""Subcommands of ``lgvln``; each module exposes ``register(subparsers)``."""
