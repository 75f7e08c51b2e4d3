"""Named evaluation sets, and what a figure is over compared with the set its source uses.

``raft-things-400`` is RAFT-Stereo's FlyingThings3D validation set, chosen as its
``core/stereo_datasets.py`` ``SceneFlowDatasets._add_things("TEST")`` chooses it: the sorted list
of TEST left views of one pass (RAFT-Stereo validates ``frames_finalpass``), then
``np.random.seed(1000)`` and the first 400 of ``np.random.permutation(len(list))``, numpy's legacy
global RandomState (MT19937), which ``np.random.RandomState(1000)`` reproduces exactly. Here the
list is built from the converted samples' ``sources`` attribute (the left view's path in the
download), so the 400 are RAFT-Stereo's frames when the conversion holds the whole TEST set of
that pass. numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import PurePosixPath
from typing import Any

import numpy as np

from dedge_data.shards import ShardSet
from training.protocols import AUTO, default_protocol
from training.protocols_bench import resolution_in

RAFT_THINGS_400 = "raft-things-400"
SUBSETS = (RAFT_THINGS_400,)
RAFT_SEED, RAFT_COUNT = 1000, 400
RAFT_PASS, PSMNET_PASS = "frames_finalpass", "frames_cleanpass"
THINGS_FOLDER, THINGS_TEST = "FlyingThings3D", "TEST"


def things_test_view(attrs: Mapping[str, Any]) -> tuple[str, str] | None:
    """(pass folder, left view path) of a FlyingThings3D TEST sample, from its ``sources``; None
    for any other sample."""
    left = PurePosixPath(str((attrs.get("sources") or {}).get("left", "")))
    parts = left.parts
    if len(parts) < 3 or parts[0] != THINGS_FOLDER or parts[2] != THINGS_TEST:
        return None
    return parts[1], str(left)


def raft_things_indices(n: int) -> list[int]:
    """The positions RAFT-Stereo keeps of an n-frame sorted TEST list (ascending)."""
    permutation = np.random.RandomState(RAFT_SEED).permutation(n)
    return sorted(int(i) for i in permutation[:RAFT_COUNT])


def raft_things_400(samples: Sequence[tuple[str, Mapping[str, Any]]]) -> tuple[list[str], dict]:
    """The keys of RAFT-Stereo's 400 validation frames among ``samples`` ((key, attrs) pairs), in
    its order, and the record of how they were chosen. The finalpass frames are used when the
    samples hold them, else the one other pass they hold; ValueError without FlyingThings3D TEST
    samples, or with two passes and no finalpass."""
    views: dict[str, list[tuple[str, str]]] = {}
    for key, attrs in samples:
        view = things_test_view(attrs)
        if view is not None:
            views.setdefault(view[0], []).append((view[1], key))
    if not views:
        raise ValueError(f"--subset {RAFT_THINGS_400}: no FlyingThings3D TEST samples in the selection "
                         f"(convert sceneflow --split test --subset flyingthings3d)")
    chosen = RAFT_PASS if RAFT_PASS in views else next(iter(views)) if len(views) == 1 else None
    if chosen is None:
        raise ValueError(f"--subset {RAFT_THINGS_400}: the selection holds {' and '.join(sorted(views))} "
                         f"frames but no {RAFT_PASS}; select one pass with --dataset or a shard folder")
    listing = sorted(views[chosen])           # RAFT-Stereo: sorted(glob(.../TEST/*/*/left/*.png))
    keys = [listing[i][1] for i in raft_things_indices(len(listing))]
    record = {"name": RAFT_THINGS_400, "images": len(keys), "of": len(listing), "pass": chosen,
              "rule": "RAFT-Stereo core/stereo_datasets.py: sorted TEST left views, np.random.seed(1000), "
                      "permutation(n)[:400]"}
    if chosen != RAFT_PASS:
        record["note"] = f"over {chosen} frames; RAFT-Stereo validates {RAFT_PASS}"
    return keys, record


def set_notes(protocols: set[str], samples: Sequence[tuple[str, Mapping[str, Any]]],
              subset: str | None) -> list[str]:
    """Sentences saying where the scored samples differ from the set the protocol's source scores."""
    views = [things_test_view(attrs) for _, attrs in samples]
    passes = sorted({v[0] for v in views if v is not None})
    others = sum(v is None for v in views)
    notes = []
    if "raft-stereo" in protocols and subset != RAFT_THINGS_400 and passes:
        notes.append(f"raft-stereo: over {len(samples)} frames; RAFT-Stereo validates {RAFT_COUNT} FlyingThings3D "
                     f"TEST {RAFT_PASS} frames (--subset {RAFT_THINGS_400})")
    if "sceneflow-psmnet" in protocols and (passes or others) and (passes != [PSMNET_PASS] or others or subset):
        what = f"{', '.join(passes) or 'no FlyingThings3D TEST'} frames"
        notes.append(f"sceneflow-psmnet: over {len(samples)} samples ({what}"
                     f"{f', {others} of other sets' if others else ''}{f', subset {subset}' if subset else ''}); "
                     f"PSMNet tests every FlyingThings3D TEST {PSMNET_PASS} frame")
    return notes


def middlebury_context(key: str, attrs: Mapping[str, Any]) -> dict[str, Any]:
    """A Middlebury sample's resolution (the MiddEval3 folder of its left view, or of its key),
    ndisp and isint (its ``calibration`` attribute): what the middlebury preset scales, clips and
    rounds by."""
    calibration = attrs.get("calibration") or {}
    left = str((attrs.get("sources") or {}).get("left", ""))
    return {"resolution": resolution_in(left) or resolution_in(key), "ndisp": calibration.get("ndisp"),
            "isint": calibration.get("isint")}


def select_samples(shard_path: Any, keys: Sequence[str], protocol: str,
                   subset: str | None) -> tuple[list[str], dict[str, dict], dict | None]:
    """The keys to score (``subset`` applied), each Middlebury sample's context, and the
    ``evaluated_set`` record (the subset's rule and notes on how the set differs from the
    source's), None when there is nothing to say. Reads the attributes of the SceneFlow and
    Middlebury samples only."""
    if subset is not None and subset not in SUBSETS:
        raise ValueError(f"unknown subset {subset!r}; known: {', '.join(SUBSETS)}")
    with ShardSet(shard_path) as shards:
        dataset_of = {key: shards.sample_info(key)["dataset"] for key in keys}
        attrs = {key: shards.attrs(key) for key in keys if dataset_of[key] in ("sceneflow", "middlebury")}
    chosen = None
    if subset == RAFT_THINGS_400:
        keys, chosen = raft_things_400([(k, attrs[k]) for k in keys if dataset_of[k] == "sceneflow"])
    protocols = {default_protocol(dataset_of[k]) for k in keys} if protocol == AUTO else {protocol}
    things = [(k, attrs[k]) for k in keys if dataset_of[k] == "sceneflow"]
    notes = set_notes(protocols, things, subset)
    contexts = {k: middlebury_context(k, attrs[k]) for k in keys if dataset_of[k] == "middlebury"}
    record = None if chosen is None and not notes else {"subset": chosen, "notes": notes}
    return list(keys), contexts, record


__all__ = ["RAFT_THINGS_400", "SUBSETS", "middlebury_context", "raft_things_400", "raft_things_indices",
           "select_samples", "set_notes", "things_test_view"]
