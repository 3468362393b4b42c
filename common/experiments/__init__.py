"""Experiment suites and their reports: the paper's tables and figures from single-process runs.

    ecl experiment --suite configs/experiments/smoke.yaml [--parallel 2]    # suite.py, runner.py
    ecl report runs/experiments/smoke [--out docs/results/smoke]            # report.py and the modules it uses

suite.py (grid file) -> runner.py (subprocesses, DONE markers, resume) -> runs.py (metrics read back) ->
tables.py / plots.py / crossplay.py / claims.py -> report.py (docs/results/<suite>/README.md).
"""
