"""One module per ``arcloop`` subcommand (see arcloop.cli.COMMANDS)."""
