"""Subcommands of the ``deckland`` CLI; each module has ``register(subparsers)``."""
