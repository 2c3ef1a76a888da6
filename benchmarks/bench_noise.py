"""Noise benchmark: plain first-order residual at its best gain vs the Kalman observer.

Usage: ``python benchmarks/bench_noise.py [--seeds 3] [--quick] [--json FILE]``
(same as ``contact-residuals benchmark-noise``; see contact_residuals/noise_benchmark.py).
"""

from __future__ import annotations

import sys

from contact_residuals.jobs.noise_benchmark import main

if __name__ == "__main__":
    sys.exit(main())
