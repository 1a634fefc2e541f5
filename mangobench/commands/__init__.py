"""Subcommands of the `mango` CLI (see mangobench/cli.py for the contract)."""
