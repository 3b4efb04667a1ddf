"""`python -m wmr_codegen.cli`: the same as the `wmr-codegen` command."""
import sys

from wmr_codegen.cli.app import main

sys.exit(main())
