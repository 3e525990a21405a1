"""The stages behind the commands (design, certify, simulate, tune), the typed runs they
return, the Python API (``homdisc_cli.design`` ...) and the python-control interop.
"""
