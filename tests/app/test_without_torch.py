"""Every model command on a machine without torch: the real `dedge` in a fresh interpreter where
torch cannot be imported prints one line saying what to install, exit 1, never the traceback of
the ModuleNotFoundError (issue 25). The one mechanism is the group's (dedge_data/cli/__init__.py)."""

from __future__ import annotations

import pytest

from dedge_data.cli import COMMANDS
from tests.app.test_no_torch import run_without_torch
from tests.helpers.stereo_shards import write_shard_set

CLI = "import sys\nfrom dedge_data.cli import main\nmain(sys.argv[1:], prog_name='dedge')"
TORCH_LINE = ("Error: `dedge {command}` needs torch, which is not installed: pip install torch, then "
              "pip install -e '.[train]'\n")

# The arguments that get each model command past its checks to the work that needs torch. The
# torch-free commands of training.cli, and edge-eval given a checkpoint, are what make the set.
MODEL_COMMANDS = {
    "model-info": ["dedge-agmnet"],
    "train": ["--config", "{file}"],
    "eval": ["{file}", "{shards}"],
    "predict": ["{file}", "{file}", "{file}", "-o", "{out}"],
    "edge-eval": ["{file}", "{shards}"],
}
TORCH_FREE = {"metrics"}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("no-torch")
    (root / "model.pt").write_bytes(b"any file: the check that needs torch comes first")
    return {"file": str(root / "model.pt"), "shards": str(write_shard_set(root / "shards", 1)),
            "out": str(root / "out.png")}


def test_the_model_commands_are_the_trainers_and_edge_eval():
    trainer_commands = {name for name, (target, _) in COMMANDS.items() if target.startswith("training.cli:")}
    assert set(MODEL_COMMANDS) == (trainer_commands - TORCH_FREE) | {"edge-eval"}


@pytest.mark.parametrize("command", MODEL_COMMANDS)
def test_model_command_without_torch_prints_one_line(command, inputs, tmp_path):
    args = [arg.format(**inputs) for arg in MODEL_COMMANDS[command]]
    process, report = run_without_torch(tmp_path, CLI, command, *args)
    assert (process.returncode, process.stdout) == (1, "")
    assert process.stderr == TORCH_LINE.format(command=command)
    assert report["attempts"][0]["module"] == "torch" and report["loaded"] == []
