"""``python -m homdisc_cli.cli``: the same as the ``homdisc`` console script."""

from . import main

main()
