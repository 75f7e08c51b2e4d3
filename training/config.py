"""The training configuration: one dataclass, read from YAML or JSON, overridden by CLI flags.

Example (YAML)::

    variant: dedge-agmnet
    schedule: sceneflow-pretrain
    train:
      - {path: shards/sceneflow, weight: 1.0, split: train}
      - {path: shards/cityscapes, weight: 0.5, split: train}
    val:
      - {path: shards/sceneflow, split: val}
    exclude: [lists/bad.txt]          # left out of every source above (per source: its own exclude)
    crop: [256, 512]
    batch_size: 8
    max_disp: 192
    out_dir: runs/pretrain

See docs/training.md for every field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from dedge_data.shards.storage import is_url
from training.schedules import PAPER_BASE_LR, get_preset

NULL_MEANS = {"epochs": "the preset's length", "max_steps": "no step limit"}

MODEL_SIZES = ("full", "tiny")
DEVICES = ("auto", "cpu", "cuda")
# What every rank does when any rank's loss is not finite (they agree through an all-reduce).
NONFINITE_STOP, NONFINITE_SKIP = "stop", "skip"
NONFINITE_ACTIONS = (NONFINITE_STOP, NONFINITE_SKIP)


def list_paths(value: Any, what: str) -> list[str]:
    """Exclusion lists as a config holds them: one path or a list of paths (None: none), as strings."""
    if value is None:
        return []
    paths = [value] if isinstance(value, (str, Path)) else value
    if not isinstance(paths, (list, tuple)) or not all(isinstance(p, (str, Path)) and str(p) for p in paths):
        raise ValueError(f"{what}: exclude must be a path or a list of paths, got {value!r}")
    return [str(p) for p in paths]


@dataclass
class ShardSource:
    """One shard set in the training mixture: where, how much, which part of it, and the
    exclusion lists (dedge_data/shards/exclusions.py) whose samples it leaves out."""

    path: str
    weight: float = 1.0
    split: str | None = None
    datasets: list[str] | None = None
    exclude: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.weight <= 0:
            raise ValueError(f"shard source {self.path}: weight must be > 0, got {self.weight}")
        self.exclude = list_paths(self.exclude, f"shard source {self.path}")


@dataclass
class TrainConfig:
    """Everything a training run depends on; saved into every checkpoint as a plain dict."""

    variant: str = "dedge-agmnet"
    train: list[ShardSource] = field(default_factory=list)
    val: list[ShardSource] = field(default_factory=list)
    exclude: list[str] = field(default_factory=list)  # lists left out of every train and val source
    out_dir: str = "runs/dedge"
    # Model
    model_size: str = "full"                  # "full" (paper widths) or "tiny" (tests)
    model: dict[str, Any] = field(default_factory=dict)   # ModelConfig field overrides
    max_disp: int = 192
    # Data
    crop: tuple[int, int] = (256, 512)        # (H, W), the paper's 512x256 random crops
    batch_size: int = 8
    workers: int = 2
    samples_per_epoch: int | None = None      # None: one pass over the (mixture) dataset
    augment: dict[str, Any] | None = field(default_factory=dict)  # StereoAugment kwargs ({}: crop only); None: off
    shuffle: bool = True                      # False: the same order every epoch (overfit checks)
    # Optimisation
    schedule: str = "sceneflow-pretrain"
    lr: float = PAPER_BASE_LR
    epochs: int | None = None                 # None: the preset's length
    max_steps: int | None = None              # stop after this many optimiser steps in total
    edge_weight: float | None = None          # the paper's a; None: the preset's
    smooth_gamma: float = 0.5
    betas: tuple[float, float] = (0.9, 0.999)
    grad_clip: float | None = None            # max global gradient norm; None: no clipping
    amp: bool = True                          # autocast + grad scaling, only used on CUDA
    amp_dtype: str = "float16"                # "float16" or "bfloat16"
    nonfinite: str = NONFINITE_STOP           # a non-finite loss on any rank: "stop" all, or "skip" the step on all
    # Speed (docs/training.md): cudnn.benchmark is on for CUDA unless ``deterministic``.
    channels_last: bool = False               # NHWC memory format for the 2-D part (images, 2-D convs)
    compile: bool = False                     # torch.compile the network (first steps compile)
    # Bookkeeping
    seed: int = 0
    device: str = "auto"
    deterministic: bool = False
    log_every: int = 10                       # steps between JSON-lines log records
    val_every: int = 1                        # epochs between validations (0: never)
    checkpoint_every: int = 0                 # steps between mid-epoch checkpoints (0: epoch ends only)
    val_max_samples: int | None = None

    def __post_init__(self) -> None:
        self.train = [_source(s) for s in self.train]
        self.val = [_source(s) for s in self.val]
        self.exclude = list_paths(self.exclude, "config")
        self.crop = tuple(int(v) for v in self.crop)
        self.betas = tuple(float(v) for v in self.betas)
        get_preset(self.schedule)
        if self.model_size not in MODEL_SIZES:
            raise ValueError(f"model_size must be one of {MODEL_SIZES}, got {self.model_size!r}")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {DEVICES}, got {self.device!r}")
        if self.nonfinite not in NONFINITE_ACTIONS:
            raise ValueError(f"nonfinite must be one of {NONFINITE_ACTIONS}, got {self.nonfinite!r}")
        if self.amp_dtype not in ("float16", "bfloat16"):
            raise ValueError(f"amp_dtype must be float16 or bfloat16, got {self.amp_dtype!r}")
        if len(self.crop) != 2 or min(self.crop) <= 0:
            raise ValueError(f"crop must be (H, W) with positive sizes, got {self.crop}")
        for name in ("batch_size", "max_disp", "log_every"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        self._check_optimisation_numbers()
        if self.edge_weight is not None and not 0.0 <= self.edge_weight <= 1.0:
            raise ValueError(f"edge_weight (a) must be in [0, 1], got {self.edge_weight}")

    def _check_optimisation_numbers(self) -> None:
        """nan passes a ``<= 0`` test, and ``epochs: 0`` would train nothing and report success."""
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be a finite number > 0, got {self.lr}")
        if self.grad_clip is not None and not (math.isfinite(self.grad_clip) and self.grad_clip > 0):
            raise ValueError(f"grad_clip must be a finite number > 0 (null: no clipping), got {self.grad_clip}")
        for name in ("epochs", "max_steps"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1 (null: {NULL_MEANS[name]}), got {getattr(self, name)}")

    @property
    def resolved_epochs(self) -> int:
        return self.epochs if self.epochs is not None else get_preset(self.schedule).epochs

    @property
    def resolved_edge_weight(self) -> float:
        if self.edge_weight is not None:
            return self.edge_weight
        return get_preset(self.schedule).edge_weight

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> "TrainConfig":
        """Build from a plain dict; unknown keys are an error naming ``source``."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown keys {unknown}; known: {sorted(known)}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{source}: {err}") from err

    @classmethod
    def from_file(cls, path: str | Path) -> "TrainConfig":
        """Read a ``.yaml``/``.yml`` or ``.json`` file; relative shard and list paths resolve from its folder."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as err:
            raise ValueError(f"{path}: cannot read config ({err.strerror})") from err
        if path.suffix.lower() in (".yaml", ".yml"):
            import yaml  # pyyaml is needed for YAML configs only (JSON ones read without it)

            try:
                data = yaml.safe_load(text) or {}
            except yaml.YAMLError as err:
                raise ValueError(f"{path}: invalid YAML: {err}") from err
        elif path.suffix.lower() == ".json":
            try:
                data = json.loads(text)
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}: invalid JSON: {err}") from err
        else:
            raise ValueError(f"{path}: config must be .yaml, .yml or .json")
        config = cls.from_dict(data, source=str(path))
        for source in config.train + config.val:
            source.path = _from_folder(source.path, path.parent)
            source.exclude = [_from_folder(p, path.parent) for p in source.exclude]
        config.exclude = [_from_folder(p, path.parent) for p in config.exclude]
        return config

    def override(self, **changes: Any) -> "TrainConfig":
        """A copy with ``changes`` applied (None values are ignored: an unset CLI flag)."""
        changes = {k: v for k, v in changes.items() if v is not None}
        return TrainConfig.from_dict({**self.to_dict(), **changes}, source="overrides")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able plain containers (lists, not tuples), for logs and checkpoints."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


def _from_folder(location: str, folder: Path) -> str:
    """A relative path of a config file read from the file's folder; absolute paths and URLs stay."""
    if is_url(location) or Path(location).is_absolute():
        return location
    return str(folder / location)


def _source(item: ShardSource | dict | str) -> ShardSource:
    if isinstance(item, ShardSource):
        return item
    if isinstance(item, str):
        return ShardSource(item)
    if isinstance(item, dict):
        try:
            return ShardSource(**item)
        except TypeError as err:
            raise ValueError(f"shard source {item}: {err}") from err
    raise ValueError(f"shard source must be a path or a mapping, got {item!r}")
