"""What a run records and reports: the recording plan (``Recording``), the recorded signals
(``Result``) and where the wall time went (``Timing``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Result:
    """Recorded signals on the communication grid.

    Attributes
    ----------
    columns : list of str
        ``component.variable`` names, in column order (time excluded).
    time : ndarray
        Time of each row, s.
    data : ndarray
        One row per recorded time, one column per name.
    full : Result, optional
        The columns that metrics use, at every communication point (not decimated).
    """

    columns: list[str]
    time: np.ndarray
    data: np.ndarray
    full: Result | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"'{name}' was not recorded") from None

@dataclass
class Recording:
    """What to record: per slave, value references and the column names they fill, every
    ``decimation``-th communication point; ``full_rate`` names (a subset, e.g. the signals of
    metrics) are also kept at every point.

    ``typed`` lists non-Real variables as (slave index, FMI type, value references); their
    columns come last in ``names``, are read at recorded points only (``Slave.get_typed``,
    as numbers) and make the master step in Python.

    """

    vrs: dict[int, np.ndarray] = field(default_factory=dict)
    names: list[str] = field(default_factory=list)
    decimation: int = 1
    full_rate: list[str] = field(default_factory=list)
    typed: list[tuple[int, str, np.ndarray]] = field(default_factory=list)

@dataclass
class Timing:
    """Wall-clock split of a run, s: inside each kind of slave call, and in total."""

    set_real: float = 0.0
    do_step: float = 0.0
    get_real: float = 0.0
    total: float = 0.0

    @property
    def slave_calls(self) -> float:
        """Time inside slave calls, s."""
        return self.set_real + self.do_step + self.get_real

    @property
    def master(self) -> float:
        """Time in the master itself (everything but slave calls), s."""
        return self.total - self.slave_calls
