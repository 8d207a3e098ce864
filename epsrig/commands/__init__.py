"""Sub-commands of `epsrig`, one module each (see epsrig/cli.py)."""
