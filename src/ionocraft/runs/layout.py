"""What a run folder holds and how its files are read and written (:mod:`ionocraft.runs`).

This is the one module that knows the file names and formats of an MBRL run folder
(:class:`RunLayout`) and of a reproduction folder's metadata (:data:`RUN_META`). The
experiments write through it (:mod:`ionocraft.experiments.mbrl`), the analyses
(:mod:`ionocraft.runs.analyses`), the report (:mod:`ionocraft.report`) and the commands
read through it; it imports none of them.

An MBRL run folder (``ionocraft mbrl --out``, or a reproduction's ``work/mbrl__...``)::

    config.json           the full configuration (MBRLConfig + references), nothing else
    run_info.json         versions, threads, wall-clock times (not part of the numbers)
    trials.csv            one row per robot and trial (see ionocraft.mbrl for the columns)
    references.csv        one row per robot and reference flight (hover, random, Lie bracket,
                          oracle MPC; Lie bracket also noise-free)
    summary.csv           per controller and trial: median, percentiles, max, crash rate
    flights/trial_K.npz   states, actions, chosen primitives, steps of every robot's flight
    flights/ref_NAME.npz  the same for each reference
    models/trial_K.*      the model flown in trial K (safetensors + JSON), if kept
    models/last.*         the last trial's model (``keep_models="last"``)
    figures/*.png         the figures ``ionocraft mbrl`` draws from these files
    .ionocraft.lock       the folder's advisory lock (one writing process at a time)

Every file is written atomically (:mod:`ionocraft.runtime.files`); readers raise
:class:`~ionocraft.runtime.files.CorruptFile` naming a damaged file. :func:`discard_run`
deletes only the files listed above (:meth:`RunLayout.run_files`).

:mod:`ionocraft.mbrl` (the flights record, the configuration, the reference names) loads
torch, so it is imported where it is needed: reading tables and metadata stays light.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ionocraft.records import REFERENCE_COLUMNS, TRIAL_COLUMNS, ReferenceRow, TrialRow
from ionocraft.runtime.files import CorruptFile, atomic_open, atomic_write_json
from ionocraft.runtime.folders import LOCK_NAME, FolderLock, check_output_dir
from ionocraft.runtime.readers import (
    read_csv_rows,
    read_json,
    read_json_object,
    read_npz,
    read_text,
)
from ionocraft.runtime.tables import (  # the tables' home; re-exported for their readers
    ROWS_DIGEST,
    cells_digest,
    csv_text,
    read_csv,
    rows_digest,
    write_csv,
)

if TYPE_CHECKING:
    from ionocraft.mbrl import Flights, MBRLConfig


class InconsistentRun(CorruptFile):
    """A run folder's files are incomplete or disagree with each other or with config.json
    (rows lost from a table, a flights file missing or of another run)."""


# --------------------------------------------------------------------------- layout
_TMP = r"(?:\.{name}\.[^/]+\.tmp|\.{name}\.tmp|{name}\.tmp)"  # ours, and older fixed names


def _family(name: str, legacy_npz: str | None = None) -> re.Pattern[str]:
    """A file name pattern and its temporary files (atomic writes, SIGKILL leftovers)."""
    alts = [name, _TMP.format(name=name)]
    if legacy_npz:
        alts.append(legacy_npz)
    return re.compile("|".join(f"(?:{a})" for a in alts))


@dataclass(frozen=True)
class RunLayout:
    """The files of one MBRL run folder -- the one place their names are defined.

    :meth:`run_files` lists the files in the folder that a run (or ``ionocraft mbrl``'s
    figures) wrote, temporary files of interrupted writes included, and nothing else: a
    user's own file in ``flights/``, ``models/`` or ``figures/`` is not one of them."""

    root: Path

    TABLES = ("config.json", "run_info.json", "trials.csv", "references.csv", "summary.csv")
    FIGURES = ("learning_curve.png", "learning_curve_published_metric.png", "crash_rate.png",
               "mbrl_comparison.png")
    RUN_FIGURES = ("euler_{name}.png", "primitives_{name}.png",
                   "primitives_{name}_step500.png")
    """Figures named after the run folder (``ionocraft.report.mbrl_plots.plot_run``)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def config(self) -> Path:
        return self.root / "config.json"

    @property
    def run_info(self) -> Path:
        return self.root / "run_info.json"

    @property
    def trials(self) -> Path:
        return self.root / "trials.csv"

    @property
    def references(self) -> Path:
        return self.root / "references.csv"

    @property
    def summary(self) -> Path:
        return self.root / "summary.csv"

    @property
    def flights_dir(self) -> Path:
        return self.root / "flights"

    @property
    def models_dir(self) -> Path:
        return self.root / "models"

    @property
    def figures_dir(self) -> Path:
        return self.root / "figures"

    def trial_flights(self, trial: int) -> Path:
        return self.flights_dir / f"trial_{int(trial)}.npz"

    def reference_flights(self, controller: str) -> Path:
        """``controller``: a reference name, or ``lie_bracket_noise_free``; a reference
        ``student=PATH`` is stored as ``ref_student_<file name>.npz``."""
        if controller.startswith("student="):
            controller = "student_" + Path(controller[len("student="):]).name
        return self.flights_dir / f"ref_{controller}.npz"

    def model(self, name: str) -> Path:
        """``models/<name>`` (``trial_K`` or ``last``), without the suffixes."""
        return self.models_dir / name

    def figure_names(self) -> tuple[str, ...]:
        return self.FIGURES + tuple(f.format(name=self.root.name) for f in self.RUN_FIGURES)

    def _patterns(self) -> dict[Path, list[re.Pattern[str]]]:
        from ionocraft.mbrl import REFERENCES

        refs = "|".join([*(re.escape(r) for r in REFERENCES), r"student_[^/\\]+?"])
        return {
            self.root: [_family(re.escape(n)) for n in self.TABLES],
            self.flights_dir: [_family(r"trial_\d+\.npz", r"\.trial_\d+\.tmp\.npz"),
                               _family(rf"ref_(?:{refs})(?:_noise_free)?\.npz",
                                       rf"\.ref_(?:{refs})(?:_noise_free)?\.tmp\.npz")],
            self.models_dir: [_family(r"(?:trial_\d+|last)\.(?:safetensors|json)")],
            self.figures_dir: [_family(re.escape(n)) for n in self.figure_names()],
        }

    def run_files(self) -> list[Path]:
        """The files in the folder that a run wrote (see the class docstring)."""
        out: list[Path] = []
        for folder, patterns in self._patterns().items():
            if not folder.is_dir():
                continue
            for p in sorted(folder.iterdir()):
                if p.is_file() and not p.is_symlink() and any(
                        pat.fullmatch(p.name) for pat in patterns):
                    out.append(p)
        return out


# --------------------------------------------------------------------------- tables
def check_rows_digest(table: Path, column: str, value: Any, flights: Path) -> None:
    """The rows of ``table`` with ``column == value`` against the digest stored in the flights
    file ``flights`` (files written before digests existed, or rows not yet written: not
    checked); a difference raises :class:`InconsistentRun` naming the table."""
    import zipfile

    try:
        with np.load(flights, allow_pickle=False) as z:
            if ROWS_DIGEST not in z.files:
                return
            stored = str(z[ROWS_DIGEST])
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return  # a damaged flights file is reported by its own reader
    rows = [r for r in read_csv_rows(table) if r.get(column) == str(value)]
    if rows and cells_digest(rows) != stored:
        raise InconsistentRun(table, f"its rows of {column} {value} are not those the run wrote "
                                     f"(checksum in {flights.name}): the table was edited or "
                                     "damaged; restore it or start over (--restart)")


def read_trials(run_dir: str | Path) -> list[TrialRow]:
    """The rows of a run folder's trials.csv; [] while there is none (or it is empty). Each
    trial's rows are checked against the digest in its flights file
    (:func:`check_rows_digest`)."""
    layout = RunLayout(Path(run_dir))
    rows = _read_if_written(layout.trials)
    for t in sorted({int(r["trial"]) for r in rows if isinstance(r.get("trial"), int)}):
        if layout.trial_flights(t).is_file():
            check_rows_digest(layout.trials, "trial", t, layout.trial_flights(t))
    return cast(list[TrialRow], rows)


def read_references(run_dir: str | Path) -> list[ReferenceRow]:
    """The rows of a run folder's references.csv; [] while there is none (or it is empty)."""
    return cast(list[ReferenceRow], _read_if_written(RunLayout(Path(run_dir)).references))


def _read_if_written(path: Path) -> list[dict[str, Any]]:
    return read_csv(path) if path.is_file() and path.stat().st_size else []


# --------------------------------------------------------------------------- flights
def save_flights(path: Path, flights: Flights, rows: Sequence[Mapping[str, Any]] | None = None
              ) -> None:
    """``flights`` to ``path``, with :func:`rows_digest` of their table ``rows`` if given."""
    arrays: dict[str, Any] = flights.to_arrays()
    if rows is not None:
        arrays[ROWS_DIGEST] = np.array(rows_digest(rows))
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


_FLIGHT_NDIM = {"states": 3, "actions": 3, "choices": 2, "steps": 1, "crashed": 1, "stop": 1,
                "plan_ms": 0, "control_dt_s": 0, "max_steps": 0}
_FLIGHT_REQUIRED = ("states", "actions", "choices", "steps", "plan_ms")


def load_flights(path: str | Path) -> Flights:
    """The flights of one file written by a run; a truncated, garbled or wrong-shaped file
    raises :class:`~ionocraft.runtime.files.CorruptFile` naming it."""
    from ionocraft.mbrl import Flights

    path = Path(path)
    d = read_npz(path, "flights file (.npz)")
    missing = [k for k in _FLIGHT_REQUIRED if k not in d]
    if missing or not ({"crashed", "stop"} & set(d)):
        raise CorruptFile(path, f"is not a flights file: lacks the array(s) "
                                f"{missing or ['crashed or stop']}")
    for key, ndim in _FLIGHT_NDIM.items():
        if key in d and d[key].ndim != ndim:
            raise CorruptFile(path, f"array {key!r} has {d[key].ndim} dimensions, expected "
                                    f"{ndim}")
    r, t = d["actions"].shape[:2]
    shapes = {"states": (r, t + 1, 12), "actions": (r, t, 4), "choices": (r, t),
              "steps": (r,), "crashed": (r,), "stop": (r,)}
    for key, shape in shapes.items():
        if key in d and d[key].shape != shape:
            raise CorruptFile(path, f"array {key!r} has shape {d[key].shape}, expected {shape} "
                                    f"({r} robots x {t} steps)")
    for key in ("steps", "choices", "stop"):
        if key in d and d[key].dtype.kind not in "iu":
            raise CorruptFile(path, f"array {key!r} holds {d[key].dtype}, not integers")
    if len(d["steps"]) and not (0 <= int(d["steps"].min()) and int(d["steps"].max()) <= t):
        raise CorruptFile(path, f"array 'steps' holds values outside 0..{t}")
    try:
        return Flights.from_arrays(d)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise CorruptFile(path, f"is not a valid flights file: {exc}") from None


def load_trial_flights(run_dir: str | Path, trial: int) -> Flights:
    """The flights of MPC trial ``trial`` of a run folder (:func:`load_flights`)."""
    return load_flights(RunLayout(Path(run_dir)).trial_flights(trial))


# --------------------------------------------------------------------------- configuration
CONFIG_KEYS = ("mbrl", "references", "reference_trials", "oracle_trials", "params")
"""The top-level entries of a run's config.json."""
# TRIAL_COLUMNS, REFERENCE_COLUMNS: the columns a reader requires, from ionocraft.records


def read_run_config(path: str | Path) -> tuple[MBRLConfig, dict[str, Any]]:
    """A run folder's (or config.json's) configuration, its whole shape checked: exactly the
    entries :data:`CONFIG_KEYS`, ``mbrl`` a valid :class:`~ionocraft.mbrl.MBRLConfig`,
    known references, trial counts >= 1, ``params`` a table. Returns (config, the parsed
    JSON); anything else raises :class:`~ionocraft.runtime.files.CorruptFile` naming the
    file (``FileNotFoundError`` if there is none)."""
    from ionocraft.mbrl import REFERENCES, MBRLConfig, is_reference

    p = Path(path)
    if p.is_dir():
        p = RunLayout(p).config
    d = read_json(p, "run configuration (config.json)")
    what = "is not an ionocraft mbrl run configuration"
    if not isinstance(d, dict):
        raise CorruptFile(p, f"{what}: expected a JSON object, got {type(d).__name__}")
    missing = [k for k in CONFIG_KEYS if k not in d]
    extra = sorted(set(d) - set(CONFIG_KEYS))
    if missing or extra:
        raise CorruptFile(p, f"{what}: " + "; ".join(
            ([f"no {missing} entries"] if missing else [])
            + ([f"unknown entries {extra}"] if extra else [])))
    try:
        cfg = MBRLConfig.from_dict(d["mbrl"])
    except ValueError as exc:
        raise CorruptFile(p, f"{what}: 'mbrl' is not a valid MBRL configuration: {exc}"
                          ) from None
    refs = d["references"]
    if not isinstance(refs, list) or not all(isinstance(r, str) and is_reference(r)
                                             for r in refs) or len(set(refs)) != len(refs):
        raise CorruptFile(p, f"{what}: 'references' must be a list of distinct names from "
                             f"{list(REFERENCES)}, got {refs!r}")
    for key in ("reference_trials", "oracle_trials"):
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise CorruptFile(p, f"{what}: {key!r} must be an integer >= 1, got {v!r}")
    if not isinstance(d["params"], dict):
        raise CorruptFile(p, f"{what}: 'params' must be a table")
    return cfg, d


def load_config(path: str | Path) -> MBRLConfig:
    """The MBRLConfig of a run folder (or its config.json), checked (:func:`read_run_config`)."""
    return read_run_config(path)[0]


def run_settings(run_dir: str | Path) -> dict[str, Any] | None:
    """The ``mbrl`` entry of a run folder's config.json as plain data, unchecked, for labels
    and captions; None if there is no readable one (figures then fall back to the folder's
    name). Use :func:`read_run_config` where the configuration matters."""
    import json

    try:
        return dict(json.loads(RunLayout(Path(run_dir)).config.read_text())["mbrl"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def is_run(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds a run's config.json (not whether it is whole)."""
    return RunLayout(Path(run_dir)).config.is_file()


# --------------------------------------------------------------------------- discard
def _refuse_links_out(layout: RunLayout) -> None:
    """Refuse (:class:`InconsistentRun`) a run folder whose ``flights/``, ``models/`` or
    ``figures/`` is a symbolic link, or resolves outside the folder: deleting "the run's
    files" there would delete files in the link's target, outside the run folder."""
    root = layout.root.resolve()
    for d in (layout.flights_dir, layout.models_dir, layout.figures_dir):
        if not (d.is_symlink() or d.exists()):
            continue
        target = d.resolve()
        if d.is_symlink() or not target.is_relative_to(root):
            raise InconsistentRun(d, f"is a link to {target}, outside the run folder: "
                                     "deletion does not follow links out of the run folder; "
                                     "nothing deleted (remove the link, or start the run in "
                                     "a new folder)")


def discard_run(out: str | Path, *, dry_run: bool = False) -> list[Path]:
    """Delete the files a previous run wrote into ``out`` (:meth:`RunLayout.run_files`) and
    return them; the folders ``flights/``, ``models/``, ``figures/`` go too if that leaves
    them empty. Anything else -- a user's own files anywhere in the folder -- is kept. A
    non-empty folder whose config.json is not a whole run configuration
    (:func:`read_run_config`) is refused (:class:`InconsistentRun`) before anything is
    deleted or created. ``dry_run``: only check, and list what would go."""
    out = check_output_dir(out, "run folder", create=False)
    if not out.is_dir() or not any(p.name != LOCK_NAME for p in out.iterdir()):
        return []
    layout = RunLayout(out)
    try:
        read_run_config(out)
    except FileNotFoundError:
        raise InconsistentRun(layout.config, "missing: the folder does not hold an ionocraft "
                                             "mbrl run; nothing deleted") from None
    except CorruptFile as exc:
        raise InconsistentRun(layout.config, f"{exc.problem}; the folder is not taken for an "
                                             "ionocraft mbrl run, nothing deleted") from None
    _refuse_links_out(layout)
    if dry_run:
        return layout.run_files()
    with FolderLock(out, "run folder"):
        _refuse_links_out(layout)
        files = layout.run_files()
        # config.json last: a stop half-way leaves a folder that is still taken for a run
        for f in sorted(files, key=lambda f: f == layout.config):
            f.unlink(missing_ok=True)
        for d in (layout.flights_dir, layout.models_dir, layout.figures_dir):
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
    return files


# --------------------------------------------------------------------------- reproduction
RUN_META = "run_meta.json"
"""How a reproduction folder was made (see :func:`read_run_meta`)."""
REPRODUCE_CONFIG = "config.toml"
"""A reproduction folder's full configuration (its first line: the legacy quick marker)."""


def read_run_meta(out: str | Path) -> dict[str, Any] | None:
    """``<out>/run_meta.json`` (``quick``, ``beyond``, ``runs``: one entry per invocation),
    or for a folder written before it existed the ``# quick = ...`` first line of its
    config.toml (``{"quick": ..., "legacy": True}``); None for a folder without either. A
    damaged file raises :class:`~ionocraft.runtime.files.CorruptFile` naming it."""
    out = Path(out)
    path = out / RUN_META
    if path.exists():
        meta = read_json_object(path, {"quick": bool, "beyond": bool, "runs": list},
                                "reproduction run metadata file")
        return meta
    cfg = out / REPRODUCE_CONFIG
    if cfg.is_file():
        first = read_text(cfg, "TOML file").split("\n", 1)[0].strip()
        if first in ("# quick = true", "# quick = false"):
            return {"quick": first == "# quick = true", "beyond": False, "runs": [],
                    "legacy": True}
    return None


def run_is_quick(out: str | Path) -> bool:
    """Whether the reproduction in ``out`` was made with ``--quick`` (for the report's
    "Quick run" warning)."""
    meta = read_run_meta(out)
    return bool(meta and meta["quick"])


def write_run_meta(out: Path, prior: dict[str, Any] | None, *, quick: bool, beyond: bool,
                   config: str | Path | None, only: list[str] | None, executor: str) -> None:
    """Add this invocation to ``<out>/run_meta.json`` (``prior``: :func:`read_run_meta`);
    the last 100 invocations are kept."""
    from ionocraft import __version__

    runs = list(prior.get("runs", [])) if prior else []
    runs.append({"started": time.strftime("%Y-%m-%d %H:%M:%S %z"), "quick": quick,
                 "beyond": beyond, "only": list(only) if only else None,
                 "config": str(config) if config is not None else None,
                 "executor": executor, "ionocraft": __version__})
    atomic_write_json(out / RUN_META, {
        "format": "ionocraft.reproduce.run_meta", "version": 1, "quick": quick,
        "beyond": bool(beyond or (prior or {}).get("beyond", False)), "runs": runs[-100:]})


def beyond_run_names(out: str | Path) -> set[str]:
    """Names of a reproduction's beyond-the-paper MBRL runs (from its config.toml); empty if
    it has none or the file cannot be read."""
    import tomllib

    try:
        cfg = tomllib.loads((Path(out) / REPRODUCE_CONFIG).read_text())
    except (OSError, ValueError):
        return set()
    return {r.get("name") for r in cfg.get("mbrl", {}).get("runs", []) if r.get("beyond")}


__all__ = ["CONFIG_KEYS", "REFERENCE_COLUMNS", "REPRODUCE_CONFIG", "RUN_META", "TRIAL_COLUMNS",
           "ROWS_DIGEST", "InconsistentRun", "RunLayout", "check_rows_digest", "csv_text",
           "rows_digest", "beyond_run_names", "discard_run", "is_run",
           "load_config", "load_flights", "load_trial_flights", "read_csv", "read_references",
           "read_run_config", "read_run_meta", "read_trials", "run_is_quick", "run_settings",
           "save_flights", "write_csv", "write_run_meta"]
