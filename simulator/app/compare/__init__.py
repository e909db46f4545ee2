"""``collector-sim compare``: paired-seed planner sweeps, statistics and reports.

Modules, in the order data flows through them:

- ``plan``     the sweep plan: which scenario x planner x seed episodes, and the seed rule;
- ``worker``   runs one episode in a worker process (planners cached per process);
- ``backends`` local process pool or Ray, both yielding finished episodes as they complete;
- ``store``    one JSON per finished episode under ``DIR/episodes/`` (atomic; what --resume reads);
- ``sweep``    drives a backend over the missing episodes and persists each one;
- ``stats``    mean, median, IQM, bootstrap CIs, paired differences (scipy);
- ``tables``   results.csv, summary.csv, summary.json;
- ``figures``  the report's PNGs (matplotlib);
- ``report``   report.md and the self-contained report.html;
- ``cli``      the typer command.
"""
