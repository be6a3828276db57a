"""Run the analysis and the cross-check on both paper scenarios; reports in analysis/reports/.

Run: python analysis/run_studies.py
"""

import sys

from wpl_mbd.cli import main

if __name__ == "__main__":
    status = 0
    for scenario in ("paper-sim", "paper-experiment"):
        status |= main(["analyze", scenario])
    status |= main(["crosscheck", "paper-sim"])
    sys.exit(status)
