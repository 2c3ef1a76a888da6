"""Jobs over many logs and many simulations, on Dask (the only users of Dask): the
``batch`` command (:mod:`.batch`, its summary table :mod:`.summary`) and the Monte-Carlo
benchmarks (:mod:`.localization_benchmark`, :mod:`.noise_benchmark`), one task per log, per
run of pushes or per seed, on the cluster of :mod:`.cluster` (an in-process LocalCluster or
any scheduler address) or serially with the same figures.

This package sits above ``experiments`` and ``pipeline`` (DESIGN.md "Layout"); nothing below
imports it or Dask (import-linter contracts). Only :mod:`.cluster` imports Dask, and the other
modules import it when they run, so importing them (``--help``) stays cheap.
"""

__all__: list[str] = []
