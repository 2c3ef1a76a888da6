"""Monte-Carlo benchmark of contact detection and localization (see
contact_residuals/jobs/localization_benchmark.py).

Usage: python benchmarks/bench_localization.py [--contacts 1000] [--pairs 200] [--seed 0]
    [--base-state given|imu]
"""

import sys

from contact_residuals.jobs.localization_benchmark import main

if __name__ == "__main__":
    sys.exit(main())
