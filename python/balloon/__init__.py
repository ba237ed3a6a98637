"""The balloon engine from Python: scenes, runs, studies, the analysis and the
controller's law of a dielectric elastomer balloon actuator (docs/python.md).

Every function runs the same Rust code as the ``balloon`` command line:

- :class:`Scene` is a scene file, checked as the CLI checks it;
  ``scene.set("passive.g", 6.0)`` is ``--set passive.g=6.0``, its errors a
  ``ValueError`` with the CLI's message.
- :func:`simulate` is ``balloon simulate`` (without the plots); the
  :class:`Run` holds the trace and the Poincaré samples as NumPy columns and
  the summary as a dict, bit for bit what the files say.
- :func:`study` is ``balloon study``: a grid of runs in parallel with the GIL
  released; Ctrl-C stops it.
- :func:`analyze` is ``balloon analyze``; :func:`read_run` reads a folder that
  ``balloon launch`` or ``balloon simulate`` wrote.
- :class:`Controller` is the controller daemon's PD / ILC-PD law, stepped one
  :class:`Sample` at a time by a plant loop of your own.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

from . import _balloon
from ._balloon import Command, Controller, Sample, Scene, __version__

__all__ = [
    "Analysis",
    "Command",
    "Controller",
    "Run",
    "Sample",
    "Scene",
    "Table",
    "analyze",
    "read_run",
    "simulate",
    "study",
    "__version__",
]

Column = Any  # a NumPy array (float64, int64 or bool) or a list of str / None
PathLike = Union[str, "Path"]


class Table(Mapping[str, Column]):
    """A CSV file of a run as columns, in the file's order.

    A column of numbers is a float64 array (an empty cell is NaN), a count
    (``run``, ``k``, ``ticks``, ...) an int64 array, ``true``/``false`` a bool
    array, anything else a list of str with ``None`` for an empty cell. The
    numbers are parsed as the file spells them: a column equals the CSV bit
    for bit.
    """

    def __init__(self, names: Sequence[str], columns: Sequence[Column]):
        self._names = list(names)
        self._columns = dict(zip(self._names, columns))

    @property
    def columns(self) -> list[str]:
        """The column names, in the file's order."""
        return list(self._names)

    @property
    def rows(self) -> int:
        """The number of rows."""
        return len(self._columns[self._names[0]]) if self._names else 0

    def __getitem__(self, name: str) -> Column:
        try:
            return self._columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}: the columns are {', '.join(self._names)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def to_pandas(self) -> Any:
        """The table as a pandas DataFrame (pandas must be installed)."""
        return _pandas().DataFrame({name: self._columns[name] for name in self._names})

    def __repr__(self) -> str:
        return f"Table({self.rows} rows: {', '.join(self._names)})"


@dataclass
class Run:
    """One run: ``trace.csv``, ``poincare.csv`` and ``summary.json`` (and any
    other CSV file of its folder, in :attr:`tables` by file stem)."""

    trace: Table
    poincare: Table
    summary: dict
    tables: dict = field(default_factory=dict)
    path: Optional[Path] = None
    """The folder it was read from (None: a temporary one, gone)."""

    def to_pandas(self) -> Any:
        """The trace as a pandas DataFrame."""
        return self.trace.to_pandas()


@dataclass
class Analysis:
    """``balloon analyze``: ``figures`` is analysis.json (the largest Lyapunov
    exponent, the 0-1 test's K, the classification, ...), ``section`` the
    Poincaré section after the transient (poincare.csv), ``running`` the
    running exponent (lyapunov.csv)."""

    figures: dict
    section: Table
    running: Table


def simulate(scene: Optional[Scene] = None, out: Optional[PathLike] = None) -> Run:
    """Run ``scene`` (default: the built-in scene) in this process, as
    ``balloon simulate`` does, and return its :class:`Run`. With ``out`` the
    run's files stay there (trace.csv, poincare.csv, summary.json, and
    run.mcap if ``output.mcap`` is set);
    without, they are written to a temporary folder, read and deleted. The
    GIL is released while it runs."""
    scene = Scene.default() if scene is None else scene
    if out is not None:
        _balloon.simulate(scene, str(out))
        return read_run(out)
    with tempfile.TemporaryDirectory(prefix="balloon-") as tmp:
        _balloon.simulate(scene, tmp)
        run = read_run(tmp)
    run.path = None
    return run


def read_run(path: PathLike) -> Run:
    """Read the run folder at ``path`` (``balloon launch``'s or ``balloon
    simulate``'s): its summary and every CSV file in it."""
    path = Path(path)
    summary_file = path / "summary.json"
    if not summary_file.is_file():
        raise FileNotFoundError(f"{summary_file}: not a run's folder (no summary.json)")
    tables = {csv.stem: Table(*_balloon.read_table(str(csv))) for csv in sorted(path.glob("*.csv"))}
    for name in ("trace", "poincare"):
        if name not in tables:
            raise FileNotFoundError(f"{path / (name + '.csv')}: the run's folder has no {name}.csv")
    return Run(
        trace=tables["trace"],
        poincare=tables["poincare"],
        summary=json.loads(summary_file.read_text()),
        tables=tables,
        path=path,
    )


def study(
    scene: Scene,
    grid: Mapping[str, Any],
    jobs: Optional[int] = None,
    progress: Union[bool, Callable[[int, int], Any]] = False,
) -> Table:
    """Every point of ``grid`` over ``scene``, run in parallel as
    ``balloon study`` runs them: the columns of results.csv (``run``, the
    grid's keys, ``steady_max_error``, ``steady_max_error_pct``, ``stable``,
    ``diverged``, ``ticks``, ``wall_seconds``, ``error``), in run order.

    ``grid`` maps a scene key to its values: a list (``[1, 2, 3]``,
    ``["pd", "ilc-pd"]``) or the CLI's text (``"1:20:1"``, ``"1,2,3"``).
    ``jobs`` threads (default: one per core). ``progress``: True prints the
    runs done to stderr; a callable is called as ``progress(done, total)``.
    The GIL is released meanwhile; Ctrl-C (KeyboardInterrupt) stops the
    study and is raised here.
    """
    args = [f"{key}={_values(key, values)}" for key, values in grid.items()]
    callback = _progress_line if progress is True else (progress or None)
    names, columns = _balloon.study(scene, args, jobs, callback)
    return Table(names, columns)


def analyze(scene: Scene) -> Analysis:
    """Run ``balloon analyze`` on ``scene`` (open loop; its ``[analysis]``
    section says for how long): the exponent, the 0-1 test and the section."""
    text, section, running = _balloon.analyze(scene)
    return Analysis(figures=json.loads(text), section=Table(*section), running=Table(*running))


def _values(key: str, values: Any) -> str:
    if isinstance(values, str):
        return values
    if isinstance(values, (bool, int, float)):
        values = [values]
    try:
        items = list(values)
    except TypeError:
        raise TypeError(f"grid[{key!r}]: a list of values or the CLI's text, not {values!r}") from None
    return ",".join(_literal(v) for v in items)


def _literal(value: Any) -> str:
    """A value as the CLI's ``--grid`` would be given it."""
    if isinstance(value, (list, tuple, dict)):
        raise TypeError(f"{value!r}: a grid value is a number, a boolean or a string (--grid splits its values at commas)")
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()  # a NumPy scalar: its Python value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(float(value))
    return str(value)


def _progress_line(done: int, total: int) -> None:
    end = "\n" if done == total else ""
    print(f"\rstudy: {done}/{total} runs", end=end, file=sys.stderr, flush=True)


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise ImportError("to_pandas() needs pandas: pip install pandas") from None
    return pandas
