"""No unused imports, unused names or undefined names anywhere in the code, the benchmarks and the
tests: pyflakes over every package, so dead imports cannot pile up again (issue 29)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CHECKED = ("converters", "labelgen", "dedge_data", "training", "benchmarks", "reference_impls", "tests")


@pytest.mark.slow   # about 3 s of CPU
def test_pyflakes_reports_nothing() -> None:
    assert importlib.util.find_spec("pyflakes"), "pyflakes is a test dependency: pip install -e '.[test]'"
    result = subprocess.run([sys.executable, "-m", "pyflakes", *CHECKED], cwd=REPO, capture_output=True,
                            text=True)
    assert result.stdout + result.stderr == ""
    assert result.returncode == 0
