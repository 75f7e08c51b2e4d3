"""``dedge review``: what a review file saved from the QA report decided, and its exclusion list."""

from __future__ import annotations

from pathlib import Path

import click

from dedge_data import __version__
from dedge_data.files import atomic_write
from dedge_data.params import OutputFile
from dedge_data.qa.review import exclusion_list_text, read_review


@click.command()
@click.argument("review_file", metavar="FILE", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--to-list", "to_list", default=None, metavar="OUT",
              type=OutputFile(allow_dash=True),
              help="Write the excluded keys as an exclusion list (one key per line, a # header naming FILE) "
                   "for --exclude of convert, qa and eval; - writes it to stdout.")
def review(review_file: Path, to_list: Path | None) -> None:
    """Count the decisions of the review file FILE saved from a QA report, and write its excluded keys as
    an exclusion list with --to-list OUT.

    A review file is also accepted wherever an exclusion list is (--exclude); the list is for tools that
    read plain key lists, and for keeping the decisions next to the training config.
    """
    decisions = read_review(review_file)   # a ReviewError is one "Error:" line (the dedge group)
    counts = decisions.counts()
    summary = (f"{review_file}: {len(decisions.decisions)} decision(s): {counts['exclude']} exclude, "
               f"{counts['keep']} keep, {counts['undecided']} note only; report {decisions.report or 'unknown'}, "
               f"manifest sha256 {decisions.manifest_sha256 or 'unknown'}")
    if to_list is None:
        click.echo(summary)
        return
    text = exclusion_list_text(decisions, review_file, __version__)
    if str(to_list) == "-":
        click.echo(summary, err=True)
        click.echo(text, nl=False)
        return
    if to_list.resolve() == review_file.resolve():
        raise click.BadParameter(f"{to_list} is the review file itself; name another file", param_hint="--to-list")
    with atomic_write(to_list) as stream:
        stream.write(text)
    click.echo(summary)
    click.echo(f"{to_list}: exclusion list of {counts['exclude']} key(s)")
