"""One suspicion scale for every dataset: each raw signal measured against clean data of its dataset.

Raw signals have their own units and their own clean level per dataset (clean SceneFlow frames
have a "noise" of 0.2-0.4 from touching objects at one depth, clean Cityscapes frames none), so a
raw value means nothing across datasets. Each (dataset, signal) therefore has a :class:`Scale`
measured on clean synthetic data by ``benchmarks/qa_calibrate.py`` and stored in
``dedge_data/qa/calibration_table.py``:

    centre = median of the clean values,  spread = max(largest clean value - centre, FLOORS[signal])
    excess = max(0, value - centre) / spread
    score  = excess / (excess + FLAG_EXCESS)

so every clean calibration sample scores at most 1 / (1 + FLAG_EXCESS) = 1/3, a sample scores
FLAG_THRESHOLD = 0.5 exactly when it lies FLAG_EXCESS spreads above its clean centre, whatever the
dataset or signal, and the score keeps ranking beyond that (it never saturates). A dataset without
a measured entry uses DEFAULT_ENTRY: for each signal the largest centre and spread of the measured
datasets (the most tolerant). The floors keep signals that are exactly 0 on clean synthetic data
(rule mismatch, photometric gain) from flagging a rounding error.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dedge_data.qa import calibration_table

FLAG_EXCESS = 2.0      # spreads above the clean centre at which a sample is flagged
FLAG_THRESHOLD = 0.5   # the score at excess == FLAG_EXCESS: FLAG_EXCESS / (2 FLAG_EXCESS)
DEFAULT_ENTRY = "default"

# Smallest spread per signal, in the signal's own unit (docs/qa.md, "The suspicion score").
FLOORS: dict[str, float] = {
    "noise": 0.05,               # share of edge pixels
    "missed jumps": 0.05,        # share of disparity-jump pixels
    "misregistered": 0.03,       # relative support gain
    "no image support": 0.05,    # 1 - chance-corrected support
    "rule mismatch": 0.02,       # share of edge pixels
    "density outlier": 0.25,     # octaves
    "ignore excess": 0.02,       # share of the frame
    "disparity mismatch": 0.05,  # relative photometric error gain
    "merged instances": 0.03,    # share of an instance's disparity points
    "missing object": 0.002,     # share of the frame
    "ground outlier": 0.001,     # share of the frame
}


@dataclass(frozen=True)
class Scale:
    """Where the clean values of one signal lie: their median and how far above it they reach."""

    centre: float
    spread: float

    def score(self, value: float) -> float:
        """The calibrated score in [0, 1): 0.5 at FLAG_EXCESS spreads above the centre."""
        if math.isnan(value):
            return 0.0
        excess = max(0.0, value - self.centre) / self.spread
        return 1.0 if math.isinf(excess) else excess / (excess + FLAG_EXCESS)


Table = dict[str, dict[str, Scale]]


def _parse(raw: Mapping[str, Mapping[str, Iterable[float]]]) -> Table:
    return {dataset: {signal: Scale(*map(float, pair)) for signal, pair in signals.items()}
            for dataset, signals in raw.items()}


def builtin_table() -> Table:
    """The table measured on clean synthetic data (``benchmarks/qa_calibrate.py``)."""
    return _parse(calibration_table.TABLE)


def load_table(path: str | Path) -> Table:
    """A table written by :func:`save_table` (e.g. measured on your own clean data)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return _parse(data["table"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a QA calibration table ({err})") from None


def scale_for(table: Table, dataset: str, signal: str) -> Scale:
    entry = table.get(dataset) or table.get(DEFAULT_ENTRY, {})
    if signal in entry:
        return entry[signal]
    return table.get(DEFAULT_ENTRY, {}).get(signal, Scale(0.0, FLOORS.get(signal, 1.0)))


def calibrate(table: Table, dataset: str, signals: Mapping[str, float]) -> dict[str, float]:
    """Each raw signal's calibrated score for a sample of ``dataset``."""
    return {name: scale_for(table, dataset, name).score(value) for name, value in signals.items()}


def measure(samples: Iterable[tuple[str, Mapping[str, float]]]) -> Table:
    """Scales from the raw signals of clean samples, given as (dataset, signals); adds DEFAULT_ENTRY."""
    values: dict[str, dict[str, list[float]]] = {}
    for dataset, signals in samples:
        for name, value in signals.items():
            if not math.isnan(value):
                values.setdefault(dataset, {}).setdefault(name, []).append(value)
    table: Table = {}
    for dataset, signals in sorted(values.items()):
        table[dataset] = {}
        for name, clean in sorted(signals.items()):
            centre = float(np.median(clean))
            table[dataset][name] = Scale(centre, max(float(np.max(clean)) - centre, FLOORS.get(name, 0.0)))
    default: dict[str, Scale] = {}
    for entry in table.values():
        for name, scale in entry.items():
            known = default.get(name, scale)
            default[name] = Scale(max(known.centre, scale.centre), max(known.spread, scale.spread))
    table[DEFAULT_ENTRY] = dict(sorted(default.items()))
    return table


def table_data(table: Table) -> dict[str, dict[str, list[float]]]:
    """The table as plain data: dataset -> signal -> [centre, spread], rounded to 6 digits."""
    return {dataset: {name: [round(s.centre, 6), round(s.spread, 6)] for name, s in entry.items()}
            for dataset, entry in table.items()}


def save_table(path: str | Path, table: Table, provenance: Mapping[str, object]) -> None:
    Path(path).write_text(json.dumps({"provenance": dict(provenance), "table": table_data(table)}, indent=1) + "\n",
                          encoding="utf-8")
