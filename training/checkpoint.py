"""Checkpoint files and the random state they carry, apart from the loop that writes them.

A checkpoint holds only tensors and plain containers, so ``torch.load(path, weights_only=True)``
reads it and loading one never runs code. It is written to a temporary name, synced and moved into
place with ``os.replace``, so an interrupted write never leaves a truncated ``last.pt``. For an
exact resume it also holds the Python, NumPy and torch generator states (:func:`rng_state`).

The trainer writes checkpoints; evaluation and prediction only read them
(:func:`model_from_checkpoint`), which is why this is a module of its own.
"""

from __future__ import annotations

import pickle
import random
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from dedge_data.files import atomic_write
from training.model import ModelConfig, build_model

CHECKPOINT_FORMAT = "dedge-agmnet-checkpoint"
CHECKPOINT_VERSION = 1
LAST_CHECKPOINT = "last.pt"
BEST_CHECKPOINT = "best.pt"
# the class in the message of torch's weights-only unpickler when it refuses a pickled object
PICKLED_CLASS = re.compile(r"Unsupported (?:global: GLOBAL|class) ([\w.]+)")


def plain(value: Any) -> Any:
    """Tuples and numpy scalars/arrays to lists and Python numbers (weights_only-safe)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# --------------------------------------------------------------------------- random state

def seed_all(seed: int) -> None:
    """Seed the Python, NumPy and torch generators alike."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """The Python, NumPy and torch (CPU and CUDA) generator states as plain containers/tensors."""
    version, internal, gauss = random.getstate()
    np_state = np.random.get_state(legacy=False)
    state = {
        "python": [version, list(internal), gauss],
        "numpy": plain(np_state),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` captured (the CUDA states only where CUDA is present)."""
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    np_state = dict(state["numpy"])
    np_state["state"] = {"key": np.asarray(np_state["state"]["key"], dtype=np.uint32),
                         "pos": int(np_state["state"]["pos"])}
    np.random.set_state(np_state)
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# --------------------------------------------------------------------------- files

def save_atomic(payload: dict, path: Path) -> None:
    """torch.save through :func:`dedge_data.files.atomic_write`: readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as handle:
        torch.save(payload, handle)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Read a checkpoint with ``weights_only=True`` and check that it is one of ours."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    try:
        with warnings.catch_warnings():   # torch warns about pickle protocols of foreign files
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or foreign files
        raise ValueError(f"{path}: {unreadable_reason(err)}") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        holds = "a dict" if isinstance(payload, dict) else f"a {type(payload).__name__}"
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} file (it holds {holds} without "
                         f"format {CHECKPOINT_FORMAT!r}: another program's weights?)")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {payload.get('version')}, "
                         f"this code reads {CHECKPOINT_VERSION}")
    return payload


def unreadable_reason(err: Exception) -> str:
    """What a file ``torch.load(weights_only=True)`` refused is not, in one line: torch's own
    message is many lines and advises ``weights_only=False``, which would run the file's code."""
    refused = PICKLED_CLASS.search(str(err)) if isinstance(err, pickle.UnpicklingError) else None
    if refused:
        return (f"not a {CHECKPOINT_FORMAT} file: it pickles a {refused.group(1)} object (a whole "
                f"saved model? another program's file?), which dedge never unpickles: that could run code")
    return ("not a readable checkpoint: torch.load cannot read it "
            "(empty, truncated, or not a file torch.save wrote)")


def check_resumable(payload: dict, path: str | Path, variant: str, world_size: int,
                    sampler_length: int) -> None:
    """Refuse a checkpoint whose run the current one cannot continue step for step."""
    if payload["variant"] != variant:
        raise ValueError(f"{path}: checkpoint is variant {payload['variant']!r}, "
                         f"config asks for {variant!r}")
    position = payload["position"]
    if position["world_size"] != world_size:
        raise ValueError(f"{path}: written by {position['world_size']} ranks, resuming on "
                         f"{world_size}; the data order would differ")
    if position["sampler_length"] != sampler_length:
        raise ValueError(f"{path}: trained on {position['sampler_length']} samples per epoch, "
                         f"the data now has {sampler_length}")


def model_from_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> nn.Module:
    """Rebuild the network a checkpoint describes, load its weights and put it in eval mode."""
    payload = load_checkpoint(path)
    missing = [key for key in ("model_config", "variant", "model") if key not in payload]
    if missing:
        raise ValueError(f"{path}: damaged {CHECKPOINT_FORMAT} file: no {', '.join(missing)}")
    if payload["model_config"] is None:
        raise ValueError(f"{path}: checkpoint of a model without a ModelConfig; rebuild it yourself")
    model_config = ModelConfig.from_dict(payload["model_config"])
    model = build_model(payload["variant"], model_config)
    try:
        model.load_state_dict(payload["model"])
    except RuntimeError as err:   # torch's message lists every mismatched key, one per line
        raise ValueError(f"{path}: damaged {CHECKPOINT_FORMAT} file: its weights do not fit the "
                         f"{payload['variant']} network it names") from err
    return model.to(device).eval()
