"""Experiments that exercise the estimator against the simulator: the demo report and its
figures (paper Figs. 3-9), the admittance experiment of §IV (Figs. 5-6), the localization
Monte-Carlo benchmark and the timing helpers of ``benchmarks/``.

Imported lazily by the CLI; nothing below this layer imports it.
"""
