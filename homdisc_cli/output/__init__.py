"""Files and presentation: the output directory with its atomic commit and manifest,
terminal tables, plots (matplotlib, Agg), progress bars and provenance.
"""
