"""The SceneFlow raw tree (FlyingThings3D, optionally Driving and Monkaa).

Layout (docs/datasets/sceneflow.md; PSMNet dataloader/listflowfile.py)::

    OUT/FlyingThings3D/
        frames_cleanpass/{TRAIN,TEST}/A/NNNN/{left,right}/XXXX.png
        frames_finalpass/{TRAIN,TEST}/A/NNNN/{left,right}/XXXX.png     clean + blur + noise
        disparity/{TRAIN,TEST}/A/NNNN/{left,right}/XXXX.pfm           float32 px, dense
        object_index/{TRAIN,TEST}/A/NNNN/{left,right}/XXXX.pfm        object ids as float, sky = 0
        material_index/{TRAIN,TEST}/A/NNNN/{left,right}/XXXX.pfm      texture-family ids as float
    OUT/Driving/<modality>/35mm_focallength/scene_forwards/fast/{left,right}/XXXX.{png,pfm}
    OUT/Monkaa/<modality>/<scene>/{left,right}/XXXX.{png,pfm}

FlyingThings3D sequences hold frames 0006..0015, as in the real dataset; Driving frames start
at 0001 and Monkaa frames at 0000. Every scene is independent (no temporal coherence).
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

import numpy as np

from dedge_data.synthetic.photometric import final_pass
from dedge_data.synthetic.scene import make_scene
from dedge_data.synthetic.trees import FramePlan, OutputFile, TreeWriter, scene_seed

SPLITS = ("TRAIN", "TEST")
SUBSETS = ("flyingthings3d", "driving", "monkaa")
SUBSET_FOLDERS = {"flyingthings3d": "FlyingThings3D", "driving": "Driving", "monkaa": "Monkaa"}
FT3D_LETTER = "A"
FT3D_FIRST_FRAME = 6        # FlyingThings3D sequences are numbered 0006..0015
FT3D_FRAMES_PER_SEQUENCE = 10
DRIVING_FIRST_FRAME = 1
DRIVING_SEQUENCE = PurePosixPath("35mm_focallength/scene_forwards/fast")
MONKAA_FIRST_FRAME = 0
MONKAA_SCENE = "a_rain_of_stones_x2"


def plan(n: int, seed: int, splits: tuple[str, ...], subsets: tuple[str, ...] = ("flyingthings3d",),
         frames_per_sequence: int = FT3D_FRAMES_PER_SEQUENCE) -> list[FramePlan]:
    """``n`` FlyingThings3D frames per split, and ``n`` frames of each other subset asked for."""
    unknown = [s for s in subsets if s not in SUBSETS]
    if unknown:
        raise ValueError(f"unknown SceneFlow subset(s) {unknown}; choose from {list(SUBSETS)}")
    if frames_per_sequence < 1:
        raise ValueError(f"frames_per_sequence must be at least 1, got {frames_per_sequence}")
    frames = []
    for subset in subsets:
        for split in (splits if subset == "flyingthings3d" else ("TRAIN",)):
            for i in range(n):
                if subset == "flyingthings3d":
                    sequence, number = divmod(i, frames_per_sequence)
                    folder = PurePosixPath(split, FT3D_LETTER, f"{sequence:04d}")
                    stem = f"{FT3D_FIRST_FRAME + number:04d}"
                elif subset == "driving":
                    folder, stem = DRIVING_SEQUENCE, f"{DRIVING_FIRST_FRAME + i:04d}"
                else:
                    folder, stem = PurePosixPath(MONKAA_SCENE), f"{MONKAA_FIRST_FRAME + i:04d}"
                frames.append(FramePlan(split, i, scene_seed(seed, f"sceneflow/{subset}", split, i),
                                        subset, folder, stem))
    return frames


def files(frame: FramePlan, size: tuple[int, int], **options) -> list[OutputFile]:
    scene = make_scene(frame.seed, size, **options)
    final_rng = np.random.default_rng([frame.seed, 4])
    views = {
        "left": (scene.left, final_pass(scene.left, final_rng), scene.disp_left,
                 scene.object_left, scene.material_left),
        "right": (scene.right, final_pass(scene.right, final_rng), scene.disp_right,
                  scene.object_right, scene.material_right),
    }
    root, folder, stem = PurePosixPath(SUBSET_FOLDERS[frame.subset]), frame.folder, frame.stem
    records = []
    for view, (clean, final, disparity, objects, materials) in views.items():
        records += [
            OutputFile(root / "frames_cleanpass" / folder / view / f"{stem}.png", "image", (clean,)),
            OutputFile(root / "frames_finalpass" / folder / view / f"{stem}.png", "image", (final,)),
            OutputFile(root / "disparity" / folder / view / f"{stem}.pfm", "pfm", (disparity,)),
            OutputFile(root / "object_index" / folder / view / f"{stem}.pfm", "index_pfm", (objects,)),
            OutputFile(root / "material_index" / folder / view / f"{stem}.pfm", "index_pfm", (materials,)),
        ]
    return records


WRITER = TreeWriter(splits=SPLITS, root=lambda out: Path(out), plan=plan, files=files,
                    plan_options=("subsets", "frames_per_sequence"))
