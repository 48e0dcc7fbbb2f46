"""Subcommands of the ``orient`` command line, one module each (see core.cli)."""
