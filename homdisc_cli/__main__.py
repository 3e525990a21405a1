"""``python -m homdisc_cli``: the ``homdisc`` command line."""

from .cli import main

main()
