"""The architecture of docs/architecture.md, checked: import-linter's contracts in setup.cfg
(layers that only point down, labelgen pure, no torch on the data side, in dedge_data only
dedge_data.torch and dedge_data.demo import torch, no import cycles)."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_every_import_linter_contract_is_kept() -> None:
    lint_imports = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert lint_imports, "import-linter is a test dependency: pip install -e '.[test]'"
    result = subprocess.run([lint_imports, "--config", str(REPO / "setup.cfg"), "--no-cache"], cwd=REPO,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    config = configparser.ConfigParser(interpolation=None)
    config.read(REPO / "setup.cfg")
    contracts = [name for name in config.sections() if name.startswith("importlinter:contract:")]
    assert "importlinter:contract:torch-importers" in contracts
    assert f"Contracts: {len(contracts)} kept, 0 broken." in result.stdout
