"""CLI sub-commands, one module each (see workbench/cli.py)."""
