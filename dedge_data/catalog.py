"""The one table of dataset facts: what every other part of the toolkit knows about a dataset.

The converters' registry, the ``dedge convert`` and ``dedge synth`` choices, the edge rules, QA,
``export-edges`` and the demo all read this table, so adding a dataset is one converter module,
one synthetic tree writer and one entry here (docs/architecture.md, "Adding a dataset").

The table sits in the ground layer: it imports nothing of the project, and names the code that
implements a dataset (its converter class, its synthetic tree writer) as ``"module:attribute"``
strings, which the registries import on first use.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

# Values of the per-sample attribute "disparity_source": where a sample's disparity comes from.
DISPARITY_GT_DENSE = "gt-dense"  # rendered ground truth: locates every depth jump (SceneFlow)
DISPARITY_GT_LIDAR = "gt-lidar"  # sparse LiDAR ground truth (KITTI)
DISPARITY_SGM = "sgm"  # semi-global matching, not ground truth (Cityscapes)
DISPARITY_NONE = "none"  # no disparity published (KITTI test splits): disp 0, valid 0
DISPARITY_GT_MEASURED = "gt-measured"  # measured ground truth with holes: structured light (InStereo2K, Middlebury)
DISPARITY_SOURCES = (DISPARITY_GT_DENSE, DISPARITY_GT_LIDAR, DISPARITY_SGM, DISPARITY_NONE, DISPARITY_GT_MEASURED)
# Sources dense and exact enough to be the reference of edge quality and of label QA.
DENSE_DISPARITY_SOURCES = (DISPARITY_GT_DENSE,)
# The colours of the Cityscapes label space (Cityscapes, KITTI semantics): the one label table.
CITYSCAPES_PALETTE = "labelgen.cityscapes_labels:COLOURS"
# Names of the evaluation protocols a dataset defaults to (defined in training.protocols).
PROTOCOL_KITTI = "kitti"
PROTOCOL_SCENEFLOW = "sceneflow-psmnet"
PROTOCOL_OPENSTEREO = "sceneflow-openstereo"  # 0 < gt < max disparity, mean of per-image EPE
PROTOCOL_KITTI2012 = "kitti2012"  # the 2012 devkit: Out-Noc / Out-All per image, mean over images


@dataclass(frozen=True)
class DatasetFacts:
    """One dataset, as the toolkit knows it."""

    name: str                      # registry name and value of the samples' ``dataset`` attribute
    title: str                     # how people write it
    splits: tuple[str, ...]        # as ``dedge convert DATASET --split`` spells them
    synthetic_splits: tuple[str, ...]   # the same splits as ``dedge synth`` names them
    label_spec: str | None         # labelgen spec of its label space; None: no labels
    disparity_source: str          # of its training split (test splits: DISPARITY_NONE or as here)
    class_palette: str | None      # "module:attribute" of its {class id: RGB} colours; None: hashed
    converter: str                 # "module:Class" of its DatasetConverter
    synthetic_writer: str          # "module:attribute" of its synthetic TreeWriter
    subsets: tuple[str, ...] = ()  # named parts of one download (SceneFlow's three)
    default_subset: str | None = None
    # Default ``--protocol`` of ``dedge eval`` / ``dedge metrics`` (training.protocols): the
    # dataset's official scoring, or for datasets without a benchmark the one its users publish.
    eval_protocol: str = PROTOCOL_KITTI
    # (H, W) of its frames as published, for benchmarks at the real size; None where the frames
    # differ by scene (Middlebury, ETH3D) or it is not checked here. KITTI's frames differ by a few
    # pixels (370-376 x 1224-1242): the commonest, 375 x 1242.
    frame_size: tuple[int, int] | None = None
    # Its views are grey, stored as three equal channels (ETH3D two-view): a grey left view is
    # what the dataset is, so it is no sample warning there (schema.sample_warnings).
    grey_views: bool = False

    @property
    def train_split(self) -> str:
        """Its split with ground truth and labels (the first of ``splits``), as ``dedge convert``
        names it."""
        return self.splits[0]

    def synthetic_split(self, split: str) -> str:
        """``split`` as ``dedge synth`` names it: ``synthetic_splits`` lists the splits in the same
        order (SceneFlow's folders are ``TRAIN`` / ``TEST``)."""
        return self.synthetic_splits[self.splits.index(split)]


DATASETS: tuple[DatasetFacts, ...] = (
    DatasetFacts(
        name="sceneflow", title="SceneFlow (FlyingThings3D, Driving, Monkaa)",
        splits=("train", "test"), synthetic_splits=("TRAIN", "TEST"),
        label_spec="sceneflow", disparity_source=DISPARITY_GT_DENSE, class_palette=None,
        converter="converters.sceneflow:SceneFlowConverter",
        synthetic_writer="dedge_data.synthetic.sceneflow_tree:WRITER",
        subsets=("flyingthings3d", "driving", "monkaa"), default_subset="flyingthings3d",
        eval_protocol=PROTOCOL_SCENEFLOW, frame_size=(540, 960)),
    DatasetFacts(
        name="cityscapes", title="Cityscapes",
        splits=("train", "val", "test"), synthetic_splits=("train", "val", "test"),
        label_spec="cityscapes", disparity_source=DISPARITY_SGM, class_palette=CITYSCAPES_PALETTE,
        converter="converters.cityscapes:CityscapesConverter",
        synthetic_writer="dedge_data.synthetic.cityscapes_tree:WRITER", frame_size=(1024, 2048)),
    DatasetFacts(
        name="kitti2015", title="KITTI 2015",
        splits=("training", "testing"), synthetic_splits=("training", "testing"),
        label_spec="kitti2015", disparity_source=DISPARITY_GT_LIDAR, class_palette=CITYSCAPES_PALETTE,
        converter="converters.kitti2015:Kitti2015Converter",
        synthetic_writer="dedge_data.synthetic.kitti_tree:WRITER_2015", frame_size=(375, 1242)),
    DatasetFacts(
        name="kitti2012", title="KITTI 2012",
        splits=("training", "testing"), synthetic_splits=("training", "testing"),
        label_spec=None, disparity_source=DISPARITY_GT_LIDAR, class_palette=None,
        converter="converters.kitti2012:Kitti2012Converter",
        synthetic_writer="dedge_data.synthetic.kitti_tree:WRITER_2012", frame_size=(375, 1242),
        eval_protocol=PROTOCOL_KITTI2012),
    DatasetFacts(
        name="vkitti2", title="Virtual KITTI 2",
        splits=("train", "test"), synthetic_splits=("train", "test"),
        label_spec="vkitti2", disparity_source=DISPARITY_GT_DENSE,
        class_palette="converters.formats.vkitti2:CLASS_COLOURS",
        converter="converters.vkitti2:VKitti2Converter",
        synthetic_writer="dedge_data.synthetic.vkitti2_tree:WRITER", frame_size=(375, 1242)),
    DatasetFacts(
        name="fallingthings", title="FallingThings (NVIDIA FAT)",
        splits=("train", "test"), synthetic_splits=("train", "test"),
        label_spec="fallingthings", disparity_source=DISPARITY_GT_DENSE, class_palette=None,
        converter="converters.fallingthings:FallingThingsConverter",
        synthetic_writer="dedge_data.synthetic.fallingthings_tree:WRITER",
        subsets=("single", "mixed"), eval_protocol=PROTOCOL_SCENEFLOW, frame_size=(540, 960)),
    DatasetFacts(
        name="tartanair", title="TartanAir",
        splits=("train", "test"), synthetic_splits=("train", "test"),
        label_spec="tartanair-mesh-weak", disparity_source=DISPARITY_GT_DENSE, class_palette=None,
        converter="converters.tartanair:TartanAirConverter",
        synthetic_writer="dedge_data.synthetic.tartanair_tree:WRITER",
        eval_protocol=PROTOCOL_SCENEFLOW, frame_size=(480, 640)),
    DatasetFacts(
        name="sintel", title="MPI Sintel stereo",
        splits=("training",), synthetic_splits=("training",),
        label_spec=None, disparity_source=DISPARITY_GT_DENSE, class_palette=None,
        converter="converters.sintel:SintelConverter",
        synthetic_writer="dedge_data.synthetic.sintel_tree:WRITER",
        eval_protocol=PROTOCOL_OPENSTEREO, frame_size=(436, 1024)),
    DatasetFacts(
        name="instereo2k", title="InStereo2K",
        splits=("train", "test"), synthetic_splits=("train", "test"),
        label_spec=None, disparity_source=DISPARITY_GT_MEASURED, class_palette=None,
        converter="converters.instereo2k:InStereo2kConverter",
        synthetic_writer="dedge_data.synthetic.instereo2k_tree:WRITER",
        eval_protocol=PROTOCOL_OPENSTEREO),
    DatasetFacts(
        name="crestereo", title="CREStereo synthetic data",
        splits=("train",), synthetic_splits=("train",),
        label_spec=None, disparity_source=DISPARITY_GT_DENSE, class_palette=None,
        converter="converters.crestereo:CREStereoConverter",
        synthetic_writer="dedge_data.synthetic.crestereo_tree:WRITER",
        subsets=("tree", "shapenet", "reflective", "hole"), eval_protocol=PROTOCOL_OPENSTEREO),
    DatasetFacts(
        name="middlebury", title="Middlebury stereo (MiddEval3, 2014, 2021)",
        splits=("training", "test"), synthetic_splits=("training", "test"),
        label_spec=None, disparity_source=DISPARITY_GT_MEASURED, class_palette=None,
        converter="converters.middlebury:MiddleburyConverter",
        synthetic_writer="dedge_data.synthetic.middlebury_tree:WRITER",
        eval_protocol="middlebury"),
    DatasetFacts(
        name="eth3d", title="ETH3D two-view",
        splits=("training", "test"), synthetic_splits=("training", "test"),
        label_spec=None, disparity_source=DISPARITY_GT_LIDAR, class_palette=None,
        converter="converters.eth3d:Eth3dConverter",
        synthetic_writer="dedge_data.synthetic.eth3d_tree:WRITER",
        eval_protocol="eth3d", grey_views=True),
)

_BY_NAME: dict[str, DatasetFacts] = {facts.name: facts for facts in DATASETS}
if len(_BY_NAME) != len(DATASETS):  # pragma: no cover - guards edits of the table
    raise RuntimeError("dedge_data.catalog.DATASETS lists a dataset twice")

NAMES: tuple[str, ...] = tuple(facts.name for facts in DATASETS)
def facts(name: str) -> DatasetFacts:
    """The entry of dataset ``name``; KeyError listing the known datasets otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown dataset {name!r}; known: {', '.join(NAMES)}") from None


def label_spec(dataset: str) -> str | None:
    """The labelgen spec of ``dataset``'s label space, or None (unknown dataset or no labels)."""
    entry = _BY_NAME.get(dataset)
    return None if entry is None else entry.label_spec


def class_palette(dataset: str, spec: str | None = None) -> str | None:
    """Where the class colours of ``dataset``'s ``semantic`` field are (or, for a dataset the
    catalog does not know, those of the dataset whose label spec is ``spec``); None: no palette."""
    entry = _BY_NAME.get(dataset)
    if entry is not None:
        return entry.class_palette
    return next((f.class_palette for f in DATASETS if spec is not None and f.label_spec == spec), None)


def load(target: str) -> Any:
    """The object a ``"module:attribute"`` string of the table names, imported on first use."""
    module_name, attribute = target.split(":")
    return getattr(importlib.import_module(module_name), attribute)


__all__ = [
    "CITYSCAPES_PALETTE", "DATASETS", "DENSE_DISPARITY_SOURCES",
    "DISPARITY_GT_DENSE", "DISPARITY_GT_LIDAR", "DISPARITY_NONE", "DISPARITY_SGM",
    "DISPARITY_GT_MEASURED", "DISPARITY_SOURCES", "DatasetFacts", "PROTOCOL_KITTI", "PROTOCOL_KITTI2012", "PROTOCOL_OPENSTEREO",
    "PROTOCOL_SCENEFLOW", "NAMES", "class_palette", "facts", "label_spec", "load",
]
