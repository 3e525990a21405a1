"""``homdisc export``: the sampled-time controller as dependency-free C99, verified against
the Python reference.

- :mod:`.tables`: the numbers baked into the C code, read from the Python reference objects;
- :mod:`.codegen`: the C text (``NAME.h``, ``NAME.c``, ``NAME_test.c``) and
  :mod:`.readme` (``README.md``);
- :mod:`.verify`: compile with the system C compiler, compare with the reference, closed loop,
  timing;
- :mod:`.app`: :func:`run_export`, the command's logic (used by the CLI).
"""

from .app import compute_export, run_export
from .codegen import EXPORT_SCHEMES, MAX_NEWTON, PRECISIONS, generate
from .tables import plant_tables

__all__ = ["EXPORT_SCHEMES", "MAX_NEWTON", "PRECISIONS", "compute_export", "generate",
           "plant_tables", "run_export"]
