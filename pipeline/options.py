"""The choices and defaults a user sees in `--help`, and a training run's settings (`TrainConfig`).

Nothing here imports numpy, pandas, torch or matplotlib, so every verb's `--help` is instant
(issue 11 item 13). The modules that use these names import them from here and keep exporting
them (`pipeline.align.METHODS` is `pipeline.options.METHODS`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from pipeline.errors import InputError

# pipeline.align: how scans are aligned to poses
METHODS = ("interp", "nearest", "dtw")
DEFAULT_MAX_GAP_S = 0.5
# How a scan's single time (its Timestamp and RP pose time) is chosen; "median_seen" is the default.
SCAN_TIME_RULES = {
    "median_seen": "median of the per-BSS seen times",
    "header": "header stamp (scan end)",
    "mid": "midpoint of scan_start and scan_end",
}
DEFAULT_SCAN_TIME = "median_seen"

# pipeline.grid: the paper's floor tiles
DEFAULT_CELL_M = 0.33

# pipeline.features, pipeline.model, pipeline.splits, pipeline.metrics, pipeline.datasets
PAPER_FILL_DBM = -100.0
NORMS = ("scale", "zscore", "powed", "exponential", "none")
PAPER_HIDDEN: tuple[int, ...] = (256, 128, 32)
SPLITS = ("block", "location", "session", "random")
OPTIMISTIC_SPLITS = ("random",)
DEFAULT_SPLIT = "block"
DEFAULT_BLOCK_M = 1.0
PAPER_MAE_M = 0.19
NOT_DETECTED = 100.0

# pipeline.knn
METRICS = ("euclidean", "manhattan", "braycurtis")

# pipeline.train
MODELS = ("auto", "dnn", "knn", "wknn")
# Averaging more than a few networks stops helping (docs/models.md: 3–5 members); 50 is a generous
# bound that still finishes, and refuses a typo (1000000) instead of training for days.
MAX_ENSEMBLE = 50
LOSSES = ("mse", "mae")
MAX_HIDDEN = 8192  # units per layer: a 8192² float32 weight matrix is 268 MB; more would not fit


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a trained model (stored in model.json)."""

    model: str = "auto"  # "auto" | "dnn" | "knn" | "wknn"
    hidden: tuple[int, ...] = PAPER_HIDDEN
    loss: str = "mae"  # see the module docstring
    epochs: int = 100
    patience: int = 5
    min_delta: float = 0.0  # validation-loss improvement that counts (normalised target units)
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    val_fraction: float = 0.2  # of the training rows, for early stopping (DNN only)
    fill_value: float = PAPER_FILL_DBM
    norm: str = "scale"
    k: int = 3  # KNN/WKNN neighbours
    metric: str = "euclidean"  # KNN/WKNN distance (pipeline.knn.METRICS)
    threads: int = 1  # torch CPU threads while training (fixed → reproducible)
    ensemble: int = 1  # DNN: networks trained with seeds seed, seed+1, … and averaged
    ap_dropout: float = 0.0  # DNN: probability of hiding a heard AP of a training sample
    fixed_epochs: int = 0  # DNN: > 0 → train on every row for exactly this many epochs
    folds: int = 5  # auto: grouped cross-validation folds
    cv_split: str = "block"  # auto: what the folds keep together (block | location | session)
    block_m: float = DEFAULT_BLOCK_M  # auto: block edge of the folds and of the DNN's validation
    # AP hygiene (pipeline.features.fit_spec; docs/models.md "AP hygiene": off, as the numbers say)
    min_ap_rows: int = 1  # drop APs heard in fewer training rows than this
    drop_local_bssids: bool = False  # drop locally administered BSSIDs (hotspots, virtual APs)
    group_radios: bool = False  # one feature per radio: its BSSIDs' strongest reading

    @property
    def hygiene(self) -> bool:
        """Whether any AP hygiene option is on."""
        return self.min_ap_rows > 1 or self.drop_local_bssids or self.group_radios

    def validate(self) -> None:
        """Raises InputError on a setting that cannot work."""
        if self.model not in MODELS:
            raise InputError(f"unknown model {self.model!r} (choose from {', '.join(MODELS)})")
        if self.loss not in LOSSES:
            raise InputError(f"unknown loss {self.loss!r} (choose from {', '.join(LOSSES)})")
        checks = [
            (self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}"),
            (self.patience >= 1, f"patience must be >= 1, got {self.patience}"),
            (self.batch_size >= 1, f"batch size must be >= 1, got {self.batch_size}"),
            (self.lr > 0 and math.isfinite(self.lr),
             f"learning rate must be a finite positive number, got {self.lr}"),
            (0 <= self.val_fraction < 1, f"validation fraction must be in [0, 1), got {self.val_fraction}"),
            (self.k >= 1, f"k must be >= 1, got {self.k}"),
            (self.metric in METRICS, f"unknown distance {self.metric!r} (choose from {', '.join(METRICS)})"),
            (1 <= self.ensemble <= MAX_ENSEMBLE,
             f"ensemble must be in [1, {MAX_ENSEMBLE}], got {self.ensemble}"),
            (0 <= self.ap_dropout < 1, f"AP dropout must be in [0, 1), got {self.ap_dropout}"),
            (self.fixed_epochs >= 0, f"fixed epochs must be >= 0, got {self.fixed_epochs}"),
            (self.folds >= 2, f"folds must be >= 2, got {self.folds}"),
            (self.cv_split in ("block", "location", "session"),
             f"cross-validation groups must be block, location or session, got {self.cv_split!r}"),
            (math.isfinite(self.block_m) and self.block_m > 0,
             f"block size must be positive, got {self.block_m}"),
            (self.threads >= 1, f"threads must be >= 1, got {self.threads}"),
            (1 <= self.min_ap_rows <= 1_000_000,
             f"minimum AP rows (--min-ap-rows) must be in [1, 1000000], got {self.min_ap_rows}"),
            (all(1 <= h <= MAX_HIDDEN for h in self.hidden) and len(self.hidden) > 0,
             f"hidden layer sizes must be in [1, {MAX_HIDDEN}], got {self.hidden}"),
            (0 <= self.seed <= 2**32 - 1, f"seed must be in [0, {2**32 - 1}], got {self.seed}"),
            (math.isfinite(self.fill_value), f"fill value must be a finite dBm value, got {self.fill_value}"),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["hidden"] = list(self.hidden)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in known}
        if "hidden" in kwargs:
            kwargs["hidden"] = tuple(int(h) for h in kwargs["hidden"])
        return cls(**kwargs)


# Tracking (`locate --track`, pipeline/tracking.py): here so that --help needs no numpy.
TRACK_PARTICLES = 2000
NO_MAP_RADIUS_M = 1.5  # without a map: the free space is this close to a surveyed position
