"""``python -m homdisc_cli``: the ``homdisc`` command line."""

from homdisc_cli.cli import main

main()
