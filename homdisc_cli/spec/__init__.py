"""The YAML spec: the safe reader, the pydantic models, ``--set`` overrides, frozen designs
and the resource budget checked before any work starts.
"""
