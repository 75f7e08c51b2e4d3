"""Click parameter types that the commands of ``dedge_data.cli`` and ``training.cli`` share.

They live here, not in ``dedge_data.cli``, because ``training`` sits below the application layer
(docs/architecture.md) and may not import it.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from dedge_data.shards.manifest import MANIFEST_NAME, PARTIAL_SUFFIX, SHARD_SUFFIX, SIDECAR_SUFFIX


class FiniteFloatRange(click.FloatRange):
    """``click.FloatRange`` that also refuses nan and +-inf.

    Click's range compares the value with its bounds, and every comparison with nan is false, so
    ``FloatRange(min=0)`` takes ``nan`` (and ``inf`` passes any lower bound); a nan cap or
    tolerance then silently scores nothing.
    """

    name = "float range"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(number, param, ctx)


# A seed every generator the commands seed takes (numpy's SeedSequence refuses negatives, torch's
# manual_seed a seed past 64 bits); refused at parse time, naming the option, not deep in a run.
SEED = click.IntRange(0, 2**32 - 1)


class OutputFile(click.Path):
    """A file a command writes (``qa --json``, ``review --to-list``, ``--plot``): never one of a
    shard folder's own files, which writing would destroy (``qa S --json S/manifest.json`` left a
    folder no command could read). A shard folder's files: its manifest, its shards and their
    sidecars and partial files, and the run records and lock (``.dedge*``); other files in the
    folder are not its own and may be written."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(dir_okay=False, path_type=Path, **kwargs)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        path = super().convert(value, param, ctx)
        if str(path) != "-" and shard_folder_file(Path(path)):
            self.fail(f"{path} is a file of the shard folder {Path(path).parent}; name another file",
                      param, ctx)
        return path


def shard_folder_file(path: Path) -> bool:
    """Whether ``path`` names one of the files of the shard folder it lies in (OutputFile)."""
    if not (path.parent / MANIFEST_NAME).is_file():
        return False
    name = path.name
    return (name == MANIFEST_NAME or name.startswith(".dedge")
            or any(name.endswith(SHARD_SUFFIX + suffix) for suffix in ("", SIDECAR_SUFFIX, PARTIAL_SUFFIX)))


# --exclude of convert, qa and eval: exclusion lists (dedge_data/shards/exclusions.py), repeatable
EXCLUDE_LIST = click.Path(exists=True, dir_okay=False, path_type=Path)
EXCLUDE_HELP = ("Leave out the samples this list names (a text file of sample keys, FlyingThings3D's "
                "all_unused_files.txt, or a QA review file; repeatable; docs/qa.md).")


def exclude_option(command: Callable[..., Any]) -> Callable[..., Any]:
    """The ``--exclude LIST`` option (repeatable), as every command that honours lists takes it."""
    return click.option("--exclude", "exclude", multiple=True, type=EXCLUDE_LIST, metavar="LIST",
                        help=EXCLUDE_HELP)(command)


@contextlib.contextmanager
def warnings_as_lines() -> Iterator[None]:
    """Show each UserWarning raised inside as one ``warning: ...`` line on stderr (no source
    line), e.g. the list keys that match no sample."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", UserWarning)
        warnings.showwarning = lambda message, *args, **kwargs: click.echo(f"warning: {message}", err=True)
        yield
