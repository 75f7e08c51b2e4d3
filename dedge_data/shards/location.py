"""The click type of a shard folder argument, a local path or an fsspec URL."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from dedge_data.shards.storage import is_url


class ShardLocation(click.ParamType):
    """The click type of a shard folder argument: a local path (checked like ``click.Path``) or
    an fsspec URL, passed on as text. Here, below every command module, so that the commands of
    ``training.cli`` can use it as well as ``dedge_data.cli``'s."""

    name = "folder-or-url"

    def __init__(self, *, exists: bool = True, file_okay: bool = True):
        self._path = click.Path(exists=exists, file_okay=file_okay, path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Path | str:
        if is_url(value):
            return str(value)
        return self._path.convert(value, param, ctx)
