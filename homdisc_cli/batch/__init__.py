"""``homdisc batch``: design + certify + simulate many specs, in parallel, for CI.

Cases
-----
Each argument is a YAML file, a directory (its ``*.yaml`` / ``*.yml`` files, not
recursive, sorted) or a glob (``configs/**/*.yaml``; ``**`` recurses). A path that
does not exist, a glob that matches nothing, unreadable YAML or an invalid spec is a
case with status ``error``: the batch goes on.

Sweeps
------
Any value of a spec may be replaced by a *sweep marker*; the spec is then expanded
into one case per combination before validation (the expanded spec is validated as
usual)::

    mu: {sweep: [-1, -0.5, -0.25]}                       # explicit values
    h:  {sweep: {start: 0.01, stop: 0.2, num: 4, scale: log}}   # a range (scale: lin|log)
    simulation:
      x0: [{sweep: [1, 10, 100]}, 0, 0]                  # inside lists too
      t_final: {sweep: [5, 10], group: T}                # same group = zipped ...
    certify:
      k_max: {sweep: [10, 20], group: T}                 # ... (equal lengths)

Different markers (or groups) combine as a Cartesian product, in document order,
the first marker varying slowest. A ``range`` gives ``num`` values from ``start`` to
``stop`` inclusive, linearly or geometrically spaced. The marker mapping may contain
only ``sweep`` and ``group``; markers cannot be nested; at most :data:`MAX_CASES`
cases per file.

Case names: ``<name>[<key>=<value>,...]`` where ``<name>`` is the spec's ``name``
(default: the file stem), ``<key>`` the last component of the swept field's path
(``mu``, ``t_final``, ``x0[0]``; the full dotted path when two would collide) and
``<value>`` the value (``repr`` for floats: shortest round-trip). The name is written
into the expanded spec's ``name``. The output subdirectory is the name with
``[`` / ``,`` turned into ``_``, ``]`` dropped and anything outside ``[A-Za-z0-9._=+-]``
replaced by ``_`` (e.g. ``paper-si-ft_mu=-0.5_h=0.05``). Duplicate names get
``-2``, ``-3``, ...

Outputs (``-o OUT``)
--------------------
``OUT/<case>/``: ``spec.yaml`` (the expanded spec that was run), ``case.json`` (this
case's summary row), and the files of each stage (``gains.*``, ``certificate.json``,
``lambda_min.*``, ``trajectory_*.csv``, ``summary.json``, plots). ``OUT/summary.csv``,
``OUT/summary.json``, ``OUT/summary.md`` (one row per case) and ``OUT/junit.xml``
(one ``<testcase>`` per case: ``<failure>`` when a checked property fails, ``<error>``
when the case errors). Stages run in a temporary directory on the worker; their files
come back to the batch process, which writes them, so a Dask cluster needs no shared
filesystem (its workers need ``homdisc`` installed).

Case status and exit code
-------------------------
A case is ``error`` (case code 2) when its spec is bad or a stage raises; its later
stages are skipped. It is ``failed`` (1) when a stage ran but its checked property
does not hold: the certificate (``certify`` exit 1), or a divergence when
``fail_on_divergence`` is set (``simulate`` exit 1). Otherwise ``ok`` (0).
The batch exits 2 if any case is ``error`` (or there is no case), else 1 if any case
is ``failed``, else 0.

Execution
---------
``jobs`` local worker processes (``concurrent.futures.ProcessPoolExecutor``, spawn
context; default ``os.cpu_count()``; 1 = in this process), or a Dask cluster with
``scheduler=ADDRESS`` (``pip install 'homdisc[dask]'``; imported only then).
"""

from .cases import STAGES, make_cases, parse_stages
from .discovery import discover
from .reports import junit_xml, summary_csv, summary_md
from .runner import BatchResult, run_batch
from .sweeps import MAX_CASES, dir_name, expand_sweeps, find_sweeps
from .worker import EXIT_ERROR, EXIT_FAILED, EXIT_OK, STAGE_FUNCS, CaseOptions, run_case

__all__ = [
    "STAGES",
    "MAX_CASES",
    "BatchResult",
    "discover",
    "expand_sweeps",
    "find_sweeps",
    "make_cases",
    "parse_stages",
    "run_batch",
    "run_case",
    "junit_xml",
    "summary_csv",
    "summary_md",
    "dir_name",
    "CaseOptions",
    "STAGE_FUNCS",
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_ERROR",
]
