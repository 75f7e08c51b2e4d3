"""The catalog's split and frame-size facts, which synthetic/faults.py and the benchmarks read
instead of keeping their own copies (issue 29)."""

from __future__ import annotations

import pytest

from converters import registry
from dedge_data import catalog
from dedge_data.synthetic import write_tree


@pytest.mark.parametrize("name", catalog.NAMES)
def test_the_train_split_written_by_synth_is_the_one_convert_reads(tmp_path, name):
    facts = catalog.facts(name)
    root = write_tree(name, tmp_path, n=1, seed=0, size=(48, 64), splits=[facts.synthetic_split(facts.train_split)],
                      progress=False)
    refs = registry.get(name).enumerate(root, facts.train_split)
    assert len(refs) >= 1 and {ref.split for ref in refs} == {facts.train_split}


def test_synthetic_split_follows_the_order_of_splits():
    sceneflow = catalog.facts("sceneflow")
    assert (sceneflow.train_split, sceneflow.synthetic_split("train"), sceneflow.synthetic_split("test")) == (
        "train", "TRAIN", "TEST")
    assert [catalog.facts(n).train_split for n in ("cityscapes", "kitti2015", "sintel", "middlebury")] == [
        "train", "training", "training", "training"]
    with pytest.raises(ValueError):
        sceneflow.synthetic_split("TRAIN")


def test_frame_sizes_are_the_published_ones():
    sizes = {name: catalog.facts(name).frame_size for name in catalog.NAMES}
    assert sizes == {"sceneflow": (540, 960), "cityscapes": (1024, 2048), "kitti2015": (375, 1242),
                     "kitti2012": (375, 1242), "vkitti2": (375, 1242), "fallingthings": (540, 960),
                     "tartanair": (480, 640), "sintel": (436, 1024), "instereo2k": None, "crestereo": None,
                     "middlebury": None, "eth3d": None}
