"""The contract every dataset converter fulfils: list the samples of a split, decode one sample.

A dataset module knows its folder layout and nothing else: the shared pipeline
(:mod:`converters.pipeline`) does the partitioning, edge maps, validation, workers, resume and
error handling, so those behave the same for every dataset.
"""

from __future__ import annotations

import abc
import errno
import os
from collections.abc import Callable, Hashable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, ClassVar

import numpy as np

from converters.formats._files import file_type_problem
from converters.formats.errors import FormatError

EDGE_FOLDER = "depth_edge"  # modality folder of exported edge PNGs
APPLEDOUBLE_PREFIX = "._"  # macOS metadata files copied along with a tree (``._0006.png``)


class SampleError(ValueError):
    """One sample cannot be converted; names the sample and the offending file.

    ``str(e) == f"{key}: {path}: {problem}"`` so a user can go straight to the file.
    """

    def __init__(self, key: str, path: str, problem: str) -> None:
        super().__init__(f"{key}: {path}: {problem}")
        self.key = key
        self.path = path
        self.problem = problem

    def __reduce__(self) -> tuple[type, tuple[str, str, str]]:
        # picklable across worker processes despite the custom __init__
        return (type(self), (self.key, self.path, self.problem))


@dataclass(frozen=True)
class SampleRef:
    """Where one sample's files are: small, picklable, sent to worker processes.

    Attributes:
        key: unique group path in the shard set, e.g. ``kitti2015/training/000000_10``.
        split: the split as passed to ``enumerate`` (``train``, ``val``, ``training``, ...).
        root: absolute dataset root the ``sources`` are relative to.
        sources: source name (``left``, ``disp``, ``instance``, ...) -> file path relative to
            ``root`` (POSIX separators; ``../`` for a tree beside it, e.g. KITTI semantics).
        frame: the frame id inside its sequence (file stem, e.g. ``000000_10`` or ``0006``).
        subset: dataset subset (``flyingthings3d``, ``driving``, ``monkaa``) or None.
        edge_source: ``"labels"``, ``"disparity"`` or ``"none"`` (see :mod:`converters.edges`).
        absent: optional modalities this tree lacks, recorded in the sample's attributes.
    """

    key: str
    split: str
    root: str
    sources: Mapping[str, str]
    frame: str
    subset: str | None = None
    edge_source: str = "none"
    absent: tuple[str, ...] = ()

    def path(self, name: str) -> Path:
        """Absolute path of the source file of ``name``."""
        return Path(self.root) / self.sources[name]


@dataclass
class RawSample:
    """A decoded sample before edge maps: arrays as in docs/architecture.md, plus attributes.

    ``arrays`` holds ``left``/``right`` (uint8 HxWx3), ``disp`` (float32 HxW, 0 where invalid),
    ``valid`` (bool HxW) and optionally ``disp_right``, ``valid_right``, ``semantic``,
    ``instance``, ``noc_valid``, ``obj_map``, ``occlusion``.  ``attrs`` are JSON-able values.
    ``origin`` maps each array to the source file it came from, so a check can name the file.
    """

    arrays: dict[str, np.ndarray]
    attrs: dict[str, Any] = field(default_factory=dict)
    origin: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ConverterOption:
    """A dataset's own option of ``dedge convert DATASET``, passed to ``enumerate`` as ``keyword``.

    Declared by the converter as data, so the command line is built from the registry and a new
    dataset needs no command of its own. ``choices=None`` makes it a folder path.
    """

    flag: str                              # "--pass"
    keyword: str                           # enumerate()'s keyword: "pass_"
    help: str
    choices: tuple[str, ...] | None = None
    default: str | None = None


class DatasetConverter(abc.ABC):
    """One dataset's layout: ``enumerate`` the samples of a split, ``decode`` one of them."""

    #: registry name and value of the ``dataset`` attribute
    name: ClassVar[str]
    #: split names accepted by :meth:`enumerate`
    splits: ClassVar[tuple[str, ...]]
    #: the help text of ``dedge convert NAME`` (first line: the summary ``dedge convert --help`` lists)
    summary: ClassVar[str] = ""
    #: the dataset's own options of ``dedge convert NAME`` (the common ones are the pipeline's)
    options: ClassVar[tuple[ConverterOption, ...]] = ()

    @abc.abstractmethod
    def enumerate(self, root: Path, split: str, **options: Any) -> list[SampleRef]:
        """All samples of ``split`` under ``root``, in a deterministic sorted order.

        Raises:
            FileNotFoundError / ValueError: naming the folder or option that is wrong.
        """

    @abc.abstractmethod
    def decode(self, ref: SampleRef) -> RawSample:
        """Read the files of one sample; raises :class:`SampleError` naming the bad file."""

    @abc.abstractmethod
    def edge_sidecar(self, sources: Mapping[str, str]) -> str:
        """Relative path of a sample's edge PNG in the dataset's own layout (``dedge export-edges``).

        ``sources`` is the sample's ``sources`` attribute; the edge file sits where a codebase
        that reads raw files would look for it, next to the left view's modality folder.
        """

    def run_label(self, split: str, **options: Any) -> str:
        """Prefix of this run's shard file names, e.g. ``kitti2015-training`` (``-00000.h5``)."""
        return f"{self.name}-{split.lower()}"

    def check_split(self, split: str) -> None:
        """Raise a ValueError listing the valid splits when ``split`` is not one of them."""
        if split not in self.splits:
            raise ValueError(f"{self.name}: unknown split {split!r}; valid: {', '.join(self.splits)}")

    @staticmethod
    def read(ref: SampleRef, name: str, reader: Callable[..., Any], *args: Any) -> Any:
        """Call a codec on the source file of ``name``; turn any failure into a SampleError.

        A missing file (a dangling symlink or a symlink loop included), anything that is not a
        regular file (checked before it is opened: a named pipe would block), an unreadable
        file, a codec's FormatError, and a decoder that runs out of stack or memory all end up
        naming the sample and the file, which is what ``--on-error`` reports.
        """
        path = ref.path(name)
        problem = input_file_problem(path)
        if problem is not None:
            raise SampleError(ref.key, ref.sources[name], problem)
        try:
            return reader(path, *args)
        except FormatError as err:
            # a codec reading two files (labelIds + instanceIds) names the one at fault
            culprit = ref.sources[name] if Path(err.path) == path else relative_posix(Path(err.path), Path(ref.root))
            raise SampleError(ref.key, culprit, err.problem) from err
        except (OSError, ValueError) as err:
            raise SampleError(ref.key, ref.sources[name], f"unreadable ({err})") from err
        except RecursionError as err:
            raise SampleError(ref.key, ref.sources[name], "unreadable (nested too deeply to decode)") from err
        except MemoryError as err:
            raise SampleError(ref.key, ref.sources[name], "unreadable (out of memory decoding it)") from err


def input_file_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as an input file, or None when it is (or links to) a regular file.

    Only ``stat`` is used, so a named pipe is refused without being opened.
    """
    try:
        mode = path.stat().st_mode  # follows symlinks
    except (FileNotFoundError, NotADirectoryError):
        if path.is_symlink():
            return f"missing file (dangling symlink -> {os.readlink(path)})"
        return "missing file"
    except OSError as err:
        if err.errno != errno.ELOOP:
            return f"unreadable ({err.strerror})"
        return f"symlink loop ({path.name} -> {os.readlink(path)})" if path.is_symlink() else "symlink loop"
    return file_type_problem(mode)


def relative_posix(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` with forward slashes (stored in attributes and manifests).

    A file outside ``root`` (KITTI semantics next to the stereo tree) gets a ``../`` path.
    """
    return Path(os.path.relpath(path, root)).as_posix()


def require_dir(path: Path, what: str) -> Path:
    """Return ``path`` if it is a folder, else raise FileNotFoundError saying what was expected."""
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: {what} not found")
    return path


def dataset_root(root: Path, folder: str, marker: str) -> Path:
    """Accept either the dataset's own folder or its parent: ``root`` or ``root/folder``.

    ``folder`` matches without regard to case (``instereo2k/`` for ``InStereo2K/``): how an
    unpacked folder is spelled depends on who packed or renamed it. ``marker`` is a sub-folder
    the dataset folder must hold (e.g. ``training``); raises FileNotFoundError naming both places
    looked at.
    """
    root = Path(root)
    for candidate in (root, root / folder, *_spelled_otherwise(root, folder)):
        if (candidate / marker).is_dir():
            return candidate
    raise FileNotFoundError(f"{root}: neither it nor {root / folder} holds {marker}/")


def _spelled_otherwise(root: Path, folder: str) -> list[Path]:
    """The folders of ``root`` named ``folder`` in another case, sorted."""
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir()
                  if p.name != folder and p.name.casefold() == folder.casefold() and p.is_dir())


def is_appledouble(path: Path) -> bool:
    """A macOS AppleDouble companion (``._0006.png``): metadata a Mac writes beside each file on a
    foreign file system, never an image, whatever its extension says."""
    return path.name.startswith(APPLEDOUBLE_PREFIX)


def sorted_frames(folder: Path, pattern: str) -> list[Path]:
    """Entries of ``folder`` matching ``pattern`` (may span folders), sorted (never filesystem order).

    Every matching name is listed except AppleDouble companions, including those that cannot be
    read (dangling symlink, symlink loop, named pipe, folder): :meth:`DatasetConverter.read`
    reports them as that sample's error instead of the sample vanishing without a word.
    """
    return sorted(p for p in folder.glob(pattern) if not is_appledouble(p))


def frames_from_modalities(listings: Iterable[tuple[Path, str, Callable[[Path], Hashable]]]) -> list[Any]:
    """Every sample id that *any* modality of a tree lists, sorted.

    A sample is found from each file it needs, not from its left view alone: ``listings`` holds,
    per modality, ``(folder, glob pattern, to_id)``, where ``to_id`` maps a listed file to the
    sample's id (e.g. the left view's path it implies). A sample one of whose files is missing
    is still listed, so :meth:`DatasetConverter.read` reports that file as ``missing file``
    (an error, or a skip record with ``--on-error skip``) instead of the sample vanishing.
    A folder that does not exist lists nothing.
    """
    ids: set[Any] = set()
    for folder, pattern, to_id in listings:
        if folder.is_dir():
            ids.update(to_id(path) for path in sorted_frames(folder, pattern))
    return sorted(ids)


def implied_left(folder: Path, suffix: str = "", left_suffix: str = "") -> Callable[[Path], PurePosixPath]:
    """A ``to_id`` of :func:`frames_from_modalities`: a file's path relative to its modality
    ``folder``, its name's ``suffix`` replaced by ``left_suffix``, which is the left view's path
    relative to the left views' folder (``bochum_000000_000019_rightImg8bit.png`` ->
    ``bochum_000000_000019_leftImg8bit.png``; no suffix: the file is named like the left view)."""
    def to_id(path: Path) -> PurePosixPath:
        relative = PurePosixPath(relative_posix(path, folder))
        if not suffix:
            return relative
        return relative.with_name(relative.name[: -len(suffix)] + left_suffix)
    return to_id
