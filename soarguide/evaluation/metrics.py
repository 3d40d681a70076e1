"""The paper's classification metrics (Equations 2 to 8) with Wilson intervals.

A rate whose denominator is zero is undefined: it is reported as ``None``
with a note instead of raising or printing NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

Z_95 = 1.959963984540054
RATES = ("tpr", "tnr", "ppv", "npv", "acc", "ba", "f1")


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float] | None:
    """95 % Wilson score interval for a binomial proportion; None when trials == 0."""
    if trials <= 0:
        return None
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # The interval always contains p; clamping also removes rounding residue at p = 0 or 1.
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


@dataclass(frozen=True)
class Confusion:
    tp: int = 0
    tn: int = 0
    fp: int = 0
    fn: int = 0

    @classmethod
    def from_arrays(cls, truth: np.ndarray, predicted: np.ndarray) -> "Confusion":
        t = np.asarray(truth, dtype=bool)
        p = np.asarray(predicted, dtype=bool)
        return cls(int(np.sum(t & p)), int(np.sum(~t & ~p)), int(np.sum(~t & p)), int(np.sum(t & ~p)))

    def __add__(self, other: "Confusion") -> "Confusion":
        return Confusion(self.tp + other.tp, self.tn + other.tn, self.fp + other.fp, self.fn + other.fn)

    @property
    def total(self) -> int:
        return self.tp + self.tn + self.fp + self.fn

    def _ratio(self, num: int, den: int) -> float | None:
        return num / den if den else None

    @property
    def tpr(self) -> float | None:
        return self._ratio(self.tp, self.tp + self.fn)

    @property
    def tnr(self) -> float | None:
        return self._ratio(self.tn, self.tn + self.fp)

    @property
    def ppv(self) -> float | None:
        return self._ratio(self.tp, self.tp + self.fp)

    @property
    def npv(self) -> float | None:
        return self._ratio(self.tn, self.tn + self.fn)

    @property
    def acc(self) -> float | None:
        return self._ratio(self.tp + self.tn, self.total)

    @property
    def ba(self) -> float | None:
        if self.tpr is None or self.tnr is None:
            return None
        return (self.tpr + self.tnr) / 2

    @property
    def f1(self) -> float | None:
        return self._ratio(2 * self.tp, 2 * self.tp + self.fp + self.fn)

    def intervals(self) -> dict[str, tuple[float, float] | None]:
        """Wilson intervals for the proportions (BA: the mean of the TPR and TNR bounds)."""
        out = {
            "tpr": wilson_interval(self.tp, self.tp + self.fn),
            "tnr": wilson_interval(self.tn, self.tn + self.fp),
            "ppv": wilson_interval(self.tp, self.tp + self.fp),
            "npv": wilson_interval(self.tn, self.tn + self.fn),
            "acc": wilson_interval(self.tp + self.tn, self.total),
            "f1": wilson_interval(2 * self.tp, 2 * self.tp + self.fp + self.fn),
        }
        tpr_ci, tnr_ci = out["tpr"], out["tnr"]
        out["ba"] = None if tpr_ci is None or tnr_ci is None else (
            (tpr_ci[0] + tnr_ci[0]) / 2, (tpr_ci[1] + tnr_ci[1]) / 2)
        return out

    def to_dict(self, digits: int = 4) -> dict[str, Any]:
        out: dict[str, Any] = {"tp": self.tp, "tn": self.tn, "fp": self.fp, "fn": self.fn}
        notes = []
        for name in RATES:
            value = getattr(self, name)
            out[name] = None if value is None else round(value, digits)
            if value is None:
                notes.append(f"{name} undefined (zero denominator)")
        out["ci95"] = {k: None if v is None else [round(v[0], digits), round(v[1], digits)]
                       for k, v in self.intervals().items()}
        if notes:
            out["notes"] = notes
        return out


def format_rate(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"
