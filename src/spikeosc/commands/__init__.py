"""Subcommands of the `spikeosc` console script (each module registers its own on cli.app)."""
