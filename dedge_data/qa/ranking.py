"""``dedge qa --json FILE`` without ``--report``: the suspicion ranking alone, no page drawn.

A script or CI job that wants only the ranking should not pay for panels and charts, nor need a
folder for them. The samples scored are those the report would score with the same options
(selection, ``--exclude``, the seeded ``--scan`` subset, the calibration), so the JSON file is the
one ``dedge qa --report DIR --json FILE`` writes.
"""

from __future__ import annotations

import os
from pathlib import Path

from tqdm import tqdm

from dedge_data.qa.report import ReportOptions, scan_keys, select_keys
from dedge_data.qa.scoring import read_for_figures, write_suspicion_json
from dedge_data.qa.suspicion import SampleFigures, sample_figures, score_suspicion
from dedge_data.shards import ShardSet
from dedge_data.shards.exclusions import kept_keys, load_exclusions, manifest_keys


def write_ranking(shard_path: str | os.PathLike, json_path: Path,
                  options: ReportOptions = ReportOptions()) -> tuple[list[SampleFigures], int]:
    """Score the samples the report would scan and write them to ``json_path``; returns the
    scored figures (manifest order) and the number of samples selected."""
    options.check()
    table = options.table()
    with ShardSet(shard_path) as shards:
        selected = select_keys(shards, options.dataset, options.split)
        if options.exclude:
            selected = kept_keys(selected, load_exclusions(list(options.exclude)),
                                 manifest_keys(shards.manifest), shard_path)[0]
        figures = []
        for key in tqdm(scan_keys(selected, options.scan, options.seed), desc="scoring", unit="sample",
                        disable=not options.progress):
            info, attrs, arrays = read_for_figures(shards, key)
            figures.append(sample_figures(key, info, attrs, arrays, options.tolerance))
    score_suspicion(figures, table)
    write_suspicion_json(json_path, figures, shard_path)
    return figures, len(selected)
