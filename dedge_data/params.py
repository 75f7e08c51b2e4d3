"""Click parameter types that the commands of ``dedge_data.cli`` and ``training.cli`` share.

They live here, not in ``dedge_data.cli``, because ``training`` sits below the application layer
(docs/architecture.md) and may not import it.
"""

from __future__ import annotations

import math
from typing import Any

import click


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
