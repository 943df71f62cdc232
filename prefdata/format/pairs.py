"""``PairTable``, the labelled pairs in memory: converted to the stored dtypes and checked on creation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefdata.format.checks import check_labels


@dataclass
class PairTable:
    """The labelled pairs. seg: (N, 2) int64; label, oracle_label: (N, 2) float32;
    corrupted: (N,) bool; annotator: (N,) int32."""

    seg: np.ndarray
    label: np.ndarray
    oracle_label: np.ndarray
    corrupted: np.ndarray
    annotator: np.ndarray

    def __post_init__(self) -> None:
        self.seg = np.asarray(self.seg, dtype=np.int64).reshape(-1, 2)
        n = len(self.seg)
        self.label = np.asarray(self.label, dtype=np.float32).reshape(n, 2)
        self.oracle_label = np.asarray(self.oracle_label, dtype=np.float32).reshape(n, 2)
        self.corrupted = np.asarray(self.corrupted, dtype=bool).reshape(n)
        self.annotator = np.asarray(self.annotator, dtype=np.int32).reshape(n)
        check_labels(self.label, "label")

    def __len__(self) -> int:
        return len(self.seg)
