"""The data layer: run folders, their files, and the analyses read from them.

* :mod:`~ionocraft.runs.layout` -- what an MBRL run folder and a reproduction folder hold, and
  the one place their files are read and written (:class:`RunLayout`, the table and flight
  readers, :func:`discard_run`);
* :mod:`~ionocraft.runs.analyses` -- analyses of written runs from their files only (the
  comparison digest, the Lie-bracket similarity of a constrained planner, flight phases, the
  learned model's horizon errors), never by re-running them.

Everything public in :mod:`~ionocraft.runs.layout` is importable from here; the analyses are
imported as :mod:`ionocraft.runs.analyses` (they load the Lie-bracket controller).
"""

from ionocraft.runs.layout import (
    CONFIG_KEYS,
    REFERENCE_COLUMNS,
    REPRODUCE_CONFIG,
    ROWS_DIGEST,
    RUN_META,
    TRIAL_COLUMNS,
    InconsistentRun,
    RunLayout,
    beyond_run_names,
    check_rows_digest,
    csv_text,
    discard_run,
    is_run,
    load_config,
    load_flights,
    load_trial_flights,
    read_csv,
    read_references,
    read_run_config,
    read_run_meta,
    read_trials,
    rows_digest,
    run_is_quick,
    run_settings,
    save_flights,
    write_csv,
    write_run_meta,
)

__all__ = [
    "CONFIG_KEYS",
    "InconsistentRun",
    "REFERENCE_COLUMNS",
    "REPRODUCE_CONFIG",
    "ROWS_DIGEST",
    "RUN_META",
    "RunLayout",
    "TRIAL_COLUMNS",
    "beyond_run_names",
    "check_rows_digest",
    "csv_text",
    "discard_run",
    "is_run",
    "load_config",
    "load_flights",
    "load_trial_flights",
    "read_csv",
    "read_references",
    "read_run_config",
    "read_run_meta",
    "read_trials",
    "rows_digest",
    "run_is_quick",
    "run_settings",
    "save_flights",
    "write_csv",
    "write_run_meta",
]
