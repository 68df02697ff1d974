"""Batch runs over an archive of sessions: fit, diagnose or characterise every session the same
way, on a local Dask cluster or an existing one, one result row per session.

    tasks.py       what a worker runs on one session path (never raises: a failure is a row)
    settings.py    the canonical settings of a task and their hash (the resume key)
    columns.py     the names of the row's columns (parameter per current, with units)
    discover.py    the session folders named by the command line
    results.py     the results store: one durable file per finished row, consolidated Parquet
    progress.py    the progress line (done, failed, remaining, ETA)
    runner.py      the Dask client: submission, as_completed, interrupt
    population.py  parameter distributions per current across dampers, robust outliers, HTML

`workbench batch` (workbench/commands/batch.py) is the command; the window's population view
(workbench/gui/population_tab.py) is a thin layer over population.py.
"""
