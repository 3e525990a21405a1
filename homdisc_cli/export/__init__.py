"""``homdisc export``: the sampled-time controller as dependency-free C99, verified against
the Python reference (generation in :mod:`.codegen`, tables in :mod:`.tables`, compilation
and checks in :mod:`.verify`)."""
