from collections.abc import Sequence
from types import NotImplementedType

import numpy as np
import numpy.typing as npt

SHORT: int

def problem_arrays(
    gam: npt.NDArray[np.float64], w: npt.NDArray[np.float64], d: npt.NDArray[np.float64], /
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]] | None: ...
def box_arrays(
    lower: npt.NDArray[np.float64], upper: npt.NDArray[np.float64], /
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None: ...
def solve3(
    cols: Sequence[Sequence[float]],
    d: Sequence[float],
    w: Sequence[float],
    ratio_min: float,
    wrench_tol: float,
    /,
) -> list[float] | NotImplementedType | None: ...
def floor_clear(
    gam: npt.NDArray[np.float64],
    scale: npt.NDArray[np.float64],
    d: npt.NDArray[np.float64],
    floor2: float,
    /,
) -> bool: ...

class Workspace:
    shape: tuple[int, int]
    def __init__(self, m: int, n: int, settings: dict[str, float], rtol: float) -> None: ...
    def solve(
        self,
        gam: npt.NDArray[np.float64],
        w: npt.NDArray[np.float64],
        d: npt.NDArray[np.float64],
        lo: npt.NDArray[np.float64],
        hi: npt.NDArray[np.float64],
        check: bool,
        /,
    ) -> tuple[npt.NDArray[np.float64], int] | int: ...
