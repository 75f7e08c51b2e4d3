"""benchmarks/ is a package run as ``python -m benchmarks.NAME`` from the repository root: no module
edits sys.path, each has a main() and a main guard, all import side by side without shadowing the
project's packages, and import-linter keeps the library from importing benchmarks or reference_impls."""

from __future__ import annotations

import ast
import configparser
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BENCHMARKS = REPO / "benchmarks"
SHARED = {"__init__", "timing"}          # the package and what its programs share: no main
LIBRARY = ("dedge_data", "converters", "labelgen", "training")


def programs() -> list[Path]:
    return sorted(path for path in BENCHMARKS.glob("*.py") if path.stem not in SHARED)


def has_main_guard_calling_main(tree: ast.Module) -> bool:
    for node in tree.body:
        if (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
                and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"
                and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in node.test.comparators)):
            calls = [n for n in ast.walk(node) if isinstance(n, ast.Call)]
            if any(isinstance(call.func, ast.Name) and call.func.id == "main" for call in calls):
                return True
    return False


def test_no_benchmark_edits_sys_path_and_each_has_main_and_a_main_guard():
    assert {path.stem for path in programs()} >= {
        "ablation", "convert", "cost_volume", "dataset_cost", "depth_edges", "edge_eval", "gpu_check",
        "loader", "qa_calibrate", "qa_faults", "remote", "shard_layout"}
    assert not (BENCHMARKS / "labelgen.py").exists()      # the name that shadowed the labelgen package
    for path in sorted(BENCHMARKS.glob("*.py")):
        assert "sys.path" not in path.read_text(encoding="utf-8"), path.name
    for path in programs():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        mains = [node for node in tree.body if isinstance(node, ast.FunctionDef) and node.name == "main"]
        assert len(mains) == 1, f"{path.name}: no module-level main()"
        assert has_main_guard_calling_main(tree), f"{path.name}: no `if __name__ == \"__main__\": main()`"


@pytest.mark.slow   # imports torch, the CLI and every benchmark in a fresh interpreter
def test_every_benchmark_imports_from_the_repository_root_without_shadowing_a_package():
    names = [f"benchmarks.{path.stem}" for path in programs()]
    script = ("import importlib, json, sys\n"
              f"names = {names!r}\n"
              "mains = {n: callable(getattr(importlib.import_module(n), 'main', None)) for n in names}\n"
              "import labelgen, reference_impls\n"
              "print(json.dumps({'mains': mains, 'labelgen': labelgen.__file__,\n"
              "                  'reference_impls': reference_impls.__file__}))\n")
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    seen = json.loads(result.stdout.splitlines()[-1])
    assert seen["mains"] == {name: True for name in names}
    assert Path(seen["labelgen"]) == REPO / "labelgen" / "__init__.py"
    assert Path(seen["reference_impls"]) == REPO / "reference_impls" / "__init__.py"
    click_help = subprocess.run([sys.executable, "-m", "benchmarks.dataset_cost", "--help"], cwd=REPO,
                                capture_output=True, text=True, timeout=60)
    assert click_help.returncode == 0, click_help.stderr
    assert click_help.stdout.startswith("Usage: python -m benchmarks.dataset_cost [OPTIONS]")


def test_a_benchmark_runs_as_a_module_and_its_help_names_that_command():
    argparse_help = subprocess.run([sys.executable, "-m", "benchmarks.depth_edges", "--help"], cwd=REPO,
                                   capture_output=True, text=True, timeout=60)
    assert argparse_help.returncode == 0, argparse_help.stderr
    assert argparse_help.stdout.startswith("usage: python -m benchmarks.depth_edges [-h] [--repeats REPEATS]")
    assert "timed runs of each implementation, in interleaved rounds" in " ".join(argparse_help.stdout.split())


def test_a_benchmark_run_as_a_file_says_how_to_run_it_in_one_line():
    for path in programs():
        result = subprocess.run([sys.executable, str(path), "--help"], cwd=REPO, capture_output=True,
                                text=True, timeout=60)
        assert (result.returncode, result.stdout) == (1, ""), path.name
        assert result.stderr == f"run it from the repository root as: python -m benchmarks.{path.stem}\n"


def test_the_contracts_keep_the_library_and_the_references_apart(tmp_path):
    config = configparser.ConfigParser(interpolation=None)
    config.read(REPO / "setup.cfg")
    assert {"benchmarks", "reference_impls"} <= set(config["importlinter"]["root_packages"].split())
    apart = config["importlinter:contract:library-without-benchmarks"]
    assert (apart["type"], apart["source_modules"].split(), apart["forbidden_modules"].split()) == (
        "forbidden", list(LIBRARY), ["benchmarks", "reference_impls"])
    independent = config["importlinter:contract:independent-references"]
    assert independent["source_modules"].split() == ["reference_impls"]
    assert independent["forbidden_modules"].split() == [*LIBRARY, "benchmarks"]
    assert "reference_impls" not in config["options.packages.find"]["include"]   # never installed
    # A copy of the tree where labelgen imports a benchmark and a reference imports labelgen: both broken.
    for name in (*LIBRARY, "benchmarks", "reference_impls"):
        shutil.copytree(REPO / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "setup.cfg", tmp_path / "setup.cfg")
    with open(tmp_path / "labelgen" / "values.py", "a", encoding="utf-8") as values:
        values.write("\nfrom benchmarks import timing  # noqa: F401\n")
    with open(tmp_path / "reference_impls" / "cost_volume.py", "a", encoding="utf-8") as reference:
        reference.write("\nimport labelgen  # noqa: F401\n")
    lint_imports = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    result = subprocess.run([lint_imports, "--config", "setup.cfg", "--no-cache"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert "The library never imports benchmarks or reference_impls BROKEN" in result.stdout
    assert "reference_impls imports no project package BROKEN" in result.stdout
    assert "labelgen.values -> benchmarks.timing" in result.stdout
    assert "reference_impls.cost_volume -> labelgen" in result.stdout
