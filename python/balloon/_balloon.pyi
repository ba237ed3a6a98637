"""Type stubs of the extension module (python/src/*.rs); the package's
public API is balloon/__init__.py, which re-exports the classes here."""

import os
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

Column = Union[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.bool_], list[Optional[str]]]

class Scene:
    """A scene: every key of a scene file, each value checked."""

    @staticmethod
    def load(path: Union[str, "os.PathLike[str]"]) -> Scene:
        """The scene file at ``path`` (``ValueError`` with the CLI's message if it is refused, ``OSError`` if it cannot be read)."""
    @staticmethod
    def default() -> Scene:
        """The built-in default scene."""
    @staticmethod
    def from_toml(text: str, origin: str = "scene") -> Scene:
        """A scene from TOML text; ``origin`` names it in errors."""
    def set(self, key: str, value: Union[bool, int, float, str, Sequence[Any]]) -> None:
        """Set ``key`` (e.g. ``"passive.g"``) as ``--set key=value`` does; ``ValueError`` if refused."""
    def update(self, values: dict[str, Any]) -> None:
        """Set every key of ``values`` at once, as several ``--set`` are (checked once all are in)."""
    def get(self, key: str) -> Any:
        """The value at ``key`` (a section is a dict); ``KeyError`` if there is none."""
    def __getitem__(self, key: str) -> Any: ...
    def __setitem__(self, key: str, value: Union[bool, int, float, str, Sequence[Any]]) -> None: ...
    def to_toml(self) -> str:
        """The scene as TOML, every key spelled out."""
    def copy(self) -> Scene:
        """An independent copy."""
    def __eq__(self, other: object) -> bool: ...

class Sample:
    """One reading of the balloon at tick ``seq``, as the plant sends it."""

    def __init__(
        self,
        seq: int,
        t: float,
        lambda1: float,
        *,
        lambda1_dot: Optional[float] = None,
        reading_t: Optional[float] = None,
        applied_voltage: Optional[float] = None,
        applied_seq: Optional[int] = None,
        stale: bool = False,
        outage: bool = False,
        end: bool = False,
    ) -> None: ...
    @property
    def seq(self) -> int: ...
    @property
    def t(self) -> float: ...
    @property
    def lambda1(self) -> float: ...
    @property
    def lambda1_dot(self) -> Optional[float]: ...
    @property
    def reading_t(self) -> float: ...

class Command:
    """The controller's answer to a sample."""

    @property
    def seq(self) -> int: ...
    @property
    def t(self) -> float: ...
    @property
    def voltage(self) -> float:
        """The input voltage to apply until the next command, clamped to [0, v_max]."""
    @property
    def lambda_d(self) -> float: ...
    @property
    def error(self) -> float: ...
    @property
    def phi_pd(self) -> float: ...
    @property
    def phi_ilc(self) -> float: ...
    @property
    def safe(self) -> bool: ...
    @property
    def frozen(self) -> bool: ...
    @property
    def plan(self) -> list[float]: ...

class Controller:
    """The scene's PD or ILC-PD law, as the controller daemon runs it."""

    def __init__(self, scene: Scene) -> None: ...
    def step(self, sample: Sample) -> Optional[Command]:
        """The answer to ``sample``; None if the sample ends the run."""
    def timeout(self) -> Command:
        """No sample came in time: the safe voltage."""
    @property
    def lambda_eq(self) -> float: ...
    @property
    def learned(self) -> Optional[list[float]]: ...

def simulate(scene: Scene, dir: str) -> None:
    """Run ``scene`` into ``dir`` (trace.csv, poincare.csv, summary.json)."""

def analyze(scene: Scene) -> tuple[str, tuple[list[str], list[Column]], tuple[list[str], list[Column]]]:
    """analysis.json's text, then the section's and the running exponent's (header, columns)."""

def read_table(path: str) -> tuple[list[str], list[Column]]:
    """A CSV file's header and columns."""

def study(
    scene: Scene,
    grid: list[str],
    jobs: Optional[int] = None,
    progress: Optional[Callable[[int, int], Any]] = None,
) -> tuple[list[str], list[Column]]:
    """results.csv's header and columns for ``grid`` (``--grid`` arguments) over ``scene``."""
