"""``dedge convert DATASET ROOT OUT``: raw dataset trees to HDF5 shards (thin: see converters.pipeline)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from converters import registry
from converters.base import DatasetConverter, SampleError
from converters.edges import EDGE_NONE
from dedge_data import catalog
from converters.pipeline import DEFAULT_SHARD_SIZE, ON_ERROR_CHOICES, ConversionError, ConvertOptions, run_conversion
from dedge_data.cli.storage import OUT_LOCATION
from dedge_data.params import EXCLUDE_HELP, EXCLUDE_LIST, warnings_as_lines
from dedge_data.shards.info import warnings_summary
from dedge_data.shards.layout import COMPRESSIONS
from labelgen.neighbourhood import MAX_RADIUS
from labelgen.values import DEFAULT_RADIUS
from dedge_data.shards.manifest import ManifestError

ROOT = click.Path(exists=True, file_okay=False, path_type=Path)


def _check_part(ctx: click.Context, param: click.Parameter, value: int) -> int:
    """``--shard-index`` must name one of the ``--num-shards`` parts: checked by whichever of the
    two click reads second, so a part that does not exist is a usage error before anything runs."""
    given = {**ctx.params, param.name: value}
    index, parts = given.get("shard_index"), given.get("num_shards")
    if index is not None and parts is not None and index >= parts:
        raise click.BadParameter(f"{index} is not in the range 0<=x<{parts} (--num-shards {parts}).",
                                 ctx=ctx, param_hint="'--shard-index'")
    return value


def common_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """The options every ``convert`` subcommand shares (how to run, not what to read)."""
    options = [
        click.argument("root", type=ROOT),
        click.argument("out", type=OUT_LOCATION),
        click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
                     help="Processes converting, this one included (one per core; the output is the same for any number)."),
        click.option("--shard-size", type=click.IntRange(min=1), default=DEFAULT_SHARD_SIZE, show_default=True,
                     help="Samples per shard file."),
        click.option("--shard-index", type=click.IntRange(min=0), default=0, show_default=True, callback=_check_part,
                     help="Convert only shards whose number is I mod --num-shards, I below it (cluster array jobs)."),
        click.option("--num-shards", type=click.IntRange(min=1), default=1, show_default=True, callback=_check_part,
                     help="Number of parts; join the parts' folders with `dedge merge`."),
        click.option("--edge-radius", type=click.IntRange(min=1, max=MAX_RADIUS), default=DEFAULT_RADIUS,
                     show_default=True, help=f"Edge band radius in pixels, 1..{MAX_RADIUS} (docs/labels.md)."),
        click.option("--limit", type=click.IntRange(min=1), default=None,
                     help="Convert only the first N samples (sorted order)."),
        click.option("--exclude", "exclude", multiple=True, type=EXCLUDE_LIST, metavar="LIST",
                     help=EXCLUDE_HELP + " The manifest records each sample left out and its list."),
        click.option("--compression", type=click.Choice(["default", *COMPRESSIONS]), default="default",
                     show_default=True, help="Shard compression; gzip needs no plugin to read; lzf output is not byte-reproducible."),
        click.option("--chunk-checksums/--no-chunk-checksums", default=True, show_default=True,
                     help="A Fletcher32 checksum per chunk, so every read of damaged data fails (format v3); "
                          "off: about 20 % faster crops, damage then found by `dedge verify` only (format v1)."),
        click.option("--on-error", type=click.Choice(ON_ERROR_CHOICES), default="fail", show_default=True,
                     help="fail: stop at the first bad sample; skip: record it in the manifest and go on."),
        click.option("--dask", "dask_address", metavar="ADDRESS", default=None,
                     help="Run the shard tasks on this dask.distributed scheduler (shared file system)."),
        click.option("--scratch", type=click.Path(file_okay=False, path_type=Path), default=None,
                     help="OUT is a URL: write the shards first in this URL's own folder under DIR, then "
                          "upload each (default DIR: $XDG_CACHE_HOME/dedge/scratch, else "
                          "~/.cache/dedge/scratch). A rerun resumes from it; a finished run removes it."),
        click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar."),
    ]
    return functools.reduce(lambda cmd, option: option(cmd), reversed(options), command)


def _convert(ctx: click.Context, dataset: str, split: str, dataset_options: dict[str, Any]) -> None:
    """Run one conversion from the command's parameters; report problems without a traceback."""
    params = ctx.params
    options = ConvertOptions(
        workers=params["workers"], shard_size=params["shard_size"], shard_index=params["shard_index"],
        num_shards=params["num_shards"], edge_radius=params["edge_radius"], limit=params["limit"],
        compression=params["compression"], on_error=params["on_error"], dask=params["dask_address"],
        progress=params["progress"], chunk_checksums=params["chunk_checksums"],
        scratch=None if params["scratch"] is None else str(params["scratch"]),
        exclude=tuple(str(path) for path in params["exclude"]))
    command = {"command": f"dedge convert {ctx.info_name}",
               "params": {name: _plain(value) for name, value in params.items()}}
    with warnings_as_lines():  # each converter warns once per run; list keys matching nothing
        try:
            report = run_conversion(dataset, params["root"], params["out"], split, dataset_options=dataset_options,
                                    options=options, command=command)
        except (ConversionError, SampleError, ManifestError, FileNotFoundError, ValueError, KeyError) as err:
            raise click.ClickException(str(err).strip("'\"")) from err
    click.echo(f"{report.samples} samples in {report.shards} shard(s) ({report.resumed} resumed) -> {report.manifest}")
    if report.skipped:
        click.echo(f"skipped {len(report.skipped)} sample(s):", err=True)
        for skipped in report.skipped:
            click.echo(f"  {skipped.reason}", err=True)
    if report.warnings:  # converted, but worth a look: the keys are in the manifest
        click.echo(f"warnings: {warnings_summary(report.warnings)}; see dedge info {params['out']}",
                   err=True)
    if report.excluded:
        click.echo(f"excluded {len(report.excluded)} sample(s) named by --exclude lists; "
                   f"see dedge info {params['out']}", err=True)


class ConvertGroup(click.Group):
    """``dedge convert DATASET``: one subcommand per registered converter, built from the
    converter's split names, summary and own options (so a new dataset needs no code here)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        names = registry.names()  # the catalog's order first, then converters registered by users
        return [n for n in catalog.NAMES if n in names] + [n for n in names if n not in catalog.NAMES]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in registry.names():
            return None
        return dataset_command(registry.get(cmd_name))


def dataset_command(converter: DatasetConverter) -> click.Command:
    """The click command converting one dataset: common options, ``--split``, its own options."""
    own = [option.keyword for option in converter.options]

    @click.pass_context
    def run(ctx: click.Context, split: str, **params: Any) -> None:
        if (params.get("edge_source") == EDGE_NONE
                and ctx.get_parameter_source("edge_radius") is click.core.ParameterSource.COMMANDLINE):
            click.echo(f"warning: --edge-radius {params['edge_radius']} changes nothing with --edge-source "
                       "none: every edge pixel is written as 255 (unknown)", err=True)
        _convert(ctx, converter.name, split, {name: _plain(params[name]) for name in own})

    command = common_options(run)
    command = click.option("--split", type=click.Choice(converter.splits, case_sensitive=False),
                           default=converter.splits[0], show_default=True)(command)
    for option in reversed(converter.options):
        kind = ROOT if option.choices is None else click.Choice(option.choices)
        command = click.option(option.flag, option.keyword, type=kind, default=option.default,
                               show_default=option.default is not None, help=option.help)(command)
    return click.command(converter.name, help=converter.summary)(command)


def _plain(value: Any) -> Any:
    """Option values as the converters (and the run-options file) take them: paths as text."""
    if isinstance(value, tuple):                  # a repeatable option (--exclude)
        return [_plain(item) for item in value]
    return str(value) if isinstance(value, Path) else value


@click.group(cls=ConvertGroup)
def convert() -> None:
    """Convert a raw dataset tree (ROOT) into HDF5 shards with depth edges (OUT).

    OUT must be new or empty, or hold an earlier conversion: rerunning the same command resumes
    it. OUT may be an fsspec URL (s3://bucket/shards): shards are written under --scratch, checked and
    uploaded one by one, the manifest last; rerunning the command resumes from what is uploaded.

    Samples converted but worth a look (no valid ground truth, a grey left view, a disparity
    beyond the frame width) are recorded as warnings in the manifest, counted at the end of the
    run and listed by `dedge info OUT`. Samples that --exclude lists name are never converted: the
    manifest records each with its list, and `dedge info OUT` counts them.
    """
