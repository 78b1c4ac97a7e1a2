"""Command-line edge of the project: `bht` and its subcommands (files are read only here)."""
