"""The ``dedge`` command line.

Commands live in the module of the area they belong to and are imported only when run, so
``dedge synth`` never pays for importing torch, and ``dedge --help`` imports none of them: it
lists the summaries of ``COMMANDS`` (``tests/app/test_cli.py`` checks that each is the first
sentence of its command's help). To add a command, add one row to ``COMMANDS``.
"""

from __future__ import annotations

import errno
import importlib

import click

from converters.base import SampleError
from converters.formats.errors import FormatError
from dedge_data import __version__, stops
from dedge_data.shards.cache import parse_size, set_default_cache
from dedge_data.shards.storage import parse_storage_options, set_default_storage_options
from dedge_data.shards.lock import FolderLockedError
from dedge_data.shards.manifest import ManifestError

# command name -> ("module:attribute" of a click.Command, summary for `dedge --help`), in the
# order of `dedge --help`
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("dedge_data.cli.demo:demo",
             'Synthesize, convert, QA, train and evaluate Dedge-AGMNet end to end (no download).'),
    "synth": ("dedge_data.cli.synth:synth",
              'Write N synthetic stereo frames per split as a raw DATASET tree under OUT.'),
    "convert": ("dedge_data.cli.convert:convert",
                'Convert a raw dataset tree (ROOT) into HDF5 shards with depth edges (OUT).'),
    "merge": ("dedge_data.cli.shards:merge",
              'Join the shard folders PARTS of a partitioned run (--shard-index/--num-shards) into OUT.'),
    "verify": ("dedge_data.cli.shards:verify",
               'Check the shard folder OUT: checksums, schema, value ranges, missing or extra shards.'),
    "info": ("dedge_data.cli.shards:info",
             'Table of the datasets and splits in the shard folder OUT: samples, bytes, edge density.'),
    "upload": ("dedge_data.cli.storage:upload",
               'Copy the shard folder LOCAL to URL (s3://..., any fsspec URL), the manifest last.'),
    "download": ("dedge_data.cli.storage:download",
                 "Copy the shard folder at URL into LOCAL, each shard checked against the manifest's sha256."),
    "export-edges": ("dedge_data.cli.shards:export_edges",
                     "Write the edge maps of the shard folder OUT as PNGs (0/1/255) under DEST, in each dataset's layout."),
    "label-qa": ("dedge_data.cli.labels:label_qa",
                 'Precision / recall / F of depth, semantic and classic edges against disparity edges of dense ground truth, per dataset, for a raw tree or shard set at PATH (or --scenes N synthetic scenes).'),
    "edge-eval": ("dedge_data.cli.edge_eval:edge_eval",
                  'BSDS-style ODS / OIS / AP of the edge predictions PRED against the edge labels GT.'),
    "qa": ("dedge_data.cli.qa:qa",
           'Write an offline HTML report of the shard folder OUT: per-sample panels (most suspicious first), per-sample figures, dataset histograms and the depth / semantic / classic edge-quality table.'),
    "show": ("dedge_data.cli.qa:show",
             'Draw the panel of sample KEY of the shard folder OUT into a PNG file.'),
    "review": ("dedge_data.cli.review:review",
               'Count the decisions of the review file FILE saved from a QA report, and write its excluded '
               'keys as an exclusion list with --to-list OUT.'),
    "model-info": ("training.cli:model_info",
                   'Parameter counts (all / inference-only) and MACs at 512x256 and 1248x384 of VARIANT.'),
    "train": ("training.cli:train",
              'Train Dedge-AGMNet (or a variant) as the config file says; flags override it.'),
    "eval": ("training.cli:evaluate",
             "Score CHECKPOINT on SHARDS with an evaluation protocol (default: each dataset's own)."),
    "metrics": ("training.cli:metrics",
                "Score any method's disparity EST against GT (KITTI uint16 PNG or PFM; files or folders paired by name)."),
    "predict": ("training.cli:predict",
                'Disparity of LEFT RIGHT with CHECKPOINT (-o OUT), or a KITTI submission folder.'),
}

# errno values of an OSError that are the user's environment, not a bug: one line, no traceback
ENVIRONMENT_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS,
                      errno.EIO, errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.ELOOP)


PROJECT_PACKAGES = ("converters", "dedge_data", "labelgen", "training")
# The exceptions that describe bad input or a bad environment, each naming its file. Commands
# catch the ones they expect; the group's net catches all of them, so none ever reaches a user
# as a traceback.
USER_ERRORS = (SampleError, FormatError, ManifestError, FolderLockedError)
# how to install a missing top-level module, as `dedge demo` says it for torch
INSTALL_HINTS = {"torch": "pip install torch, then pip install -e '.[train]'",
                 "yaml": "pip install -e '.[train]'"}


def one_line(err: BaseException) -> str:
    """The message of a user error, for ``Error: ...``."""
    if isinstance(err, OSError) and err.filename and err.strerror:
        return f"{err.filename}: {err.strerror}"
    return str(err).strip("'\"")


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def invoke(self, ctx: click.Context) -> object:
        try:
            with stops.handling():
                return super().invoke(ctx)
        except stops.Stopped as stop:  # SIGINT / SIGTERM: what is complete, exit 130 / 143
            click.echo(str(stop), err=True)
            ctx.exit(stop.exit_code)
        except OSError as err:
            if err.errno not in ENVIRONMENT_ERRNOS:
                raise
            raise click.ClickException(one_line(err)) from err
        except USER_ERRORS as err:
            raise click.ClickException(one_line(err)) from err
        except ModuleNotFoundError as err:  # the model commands import torch when they run
            raise missing_dependency(ctx.invoked_subcommand, err) from err

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module_name, attr = COMMANDS[cmd_name][0].split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            raise missing_dependency(cmd_name, err) from err
        return getattr(module, attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list from the summaries in ``COMMANDS``, without importing any command."""
        limit = formatter.width - 6 - max(len(name) for name in COMMANDS)
        rows = [(name, _shorten(summary, limit)) for name, (_, summary) in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


def missing_dependency(command: str | None, err: ModuleNotFoundError) -> click.ClickException:
    """The one line for a command whose dependency is not installed (torch for the model
    commands, which import it only when they run); a missing project module is a bug, re-raised."""
    top = (err.name or "").split(".")[0]
    if not top or top in PROJECT_PACKAGES:
        raise err
    hint = INSTALL_HINTS.get(top, "install it (setup.cfg's extras list what each command needs)")
    return click.ClickException(f"`dedge {command}` needs {top}, which is not installed: {hint}")


def _shorten(text: str, limit: int) -> str:
    """``text`` cut at a word to fit ``limit`` characters, with ``...`` as click shortens help."""
    if len(text) <= limit:
        return text
    return text[: max(0, limit - 3)].rsplit(" ", 1)[0] + "..."


class ByteSize(click.ParamType):
    """A byte count as ``parse_size`` reads it (``20G``, ``512M``, bytes), at least 1: refused at
    parse time naming the option, not when the first shard is cached (a 0-byte cache holds none)."""

    name = "size"

    def convert(self, value, param, ctx):  # type: ignore[override]
        if isinstance(value, int):
            return value
        try:
            size = parse_size(value)
        except ValueError as err:
            self.fail(str(err), param, ctx)
        if size < 1:
            self.fail(f"{value!r} is 0 bytes; the cache must hold at least 1 byte (e.g. 20G)", param, ctx)
        return size


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="dedge")
@click.option("--storage-options", metavar="JSON", default=None,
              help="fsspec options for shard folders given as URLs, e.g. "
                   "'{\"endpoint_url\": \"http://127.0.0.1:9000\"}' (default: $DEDGE_STORAGE_OPTIONS; "
                   "credentials come from the environment or ~/.aws).")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False), default=None,
              help="Keep whole shards read from URLs in this local folder (checked against the manifest).")
@click.option("--cache-size", type=ByteSize(), default="20G", show_default=True,
              help="Most bytes the --cache folder may hold, at least 1 (least recently used shards go first).")
def main(storage_options: str | None, cache_dir: str | None, cache_size: int) -> None:
    """dedge-data: stereo datasets with depth-edge supervision, and the Dedge-AGMNet trainer."""
    try:
        set_default_storage_options(None if storage_options is None else
                                    parse_storage_options(storage_options))
        set_default_cache(cache_dir, cache_size)
    except ValueError as err:
        raise click.BadParameter(str(err)) from err


if __name__ == "__main__":  # pragma: no cover
    main()
