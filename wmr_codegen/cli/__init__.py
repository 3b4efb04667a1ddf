"""The `wmr-codegen` command line: one module per command, each parses and delegates.

  app.py        the parser (commands in --help order) and main()
  common.py     the parser class, exit codes and option helpers every command shares
  generate.py, bench.py, simulate.py, sweep.py, reproduce.py, pil.py   one command each

The entry point `wmr-codegen` is main() here; `python -m wmr_codegen.cli` runs it too.
"""
from __future__ import annotations

from wmr_codegen.cli.app import COMMANDS, build_parser, main
from wmr_codegen.cli.common import EXIT_BAD_INPUT, EXIT_STALE

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_STALE", "build_parser", "main"]
