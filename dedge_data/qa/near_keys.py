"""Close matches of a sample key that a shard set lacks (the suggestions of ``dedge show``).

``difflib`` alone ranks by shared characters, so for ``kitti2015/training/00003_10`` (one zero
short) it offers ``000035_10`` to ``000039_10`` before the frame meant, ``000003_10``. Keys whose
digit runs equal the query's as numbers (leading zeros ignored), in full or as the key's last
path parts, come first; difflib's matches follow.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence

_DIGITS = re.compile(r"\d+")


def _numeric(text: str) -> str:
    """``text`` with each run of digits written without leading zeros."""
    return _DIGITS.sub(lambda match: str(int(match.group())), text)


def same_numbers(key: str, query: str) -> bool:
    """Whether ``key`` is ``query`` up to leading zeros, or ends with it after a ``/``."""
    key, query = _numeric(key), _numeric(query.strip("/"))
    return key == query or key.endswith("/" + query)


def close_keys(query: str, keys: Sequence[str], n: int) -> list[str]:
    """At most ``n`` keys near ``query``: same numbers first (in ``keys`` order), then difflib's."""
    first = [key for key in keys if same_numbers(key, query)][:n]
    rest = [key for key in difflib.get_close_matches(query, keys, n=n + len(first)) if key not in first]
    return first + rest[:n - len(first)]
