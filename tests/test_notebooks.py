"""The experiment notebooks: their imports resolve, and a tiny version of each runs."""

from __future__ import annotations

import ast
import importlib
import os
from pathlib import Path

import nbformat
import pytest

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
NOTEBOOKS = sorted(EXPERIMENTS.glob("*.ipynb"))


def test_there_are_notebooks_and_a_readme_listing_them():
    assert NOTEBOOKS
    readme = (EXPERIMENTS / "README.md").read_text()
    for nb in NOTEBOOKS:
        assert nb.name in readme


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_imports_resolve(path):
    nb = nbformat.read(path, as_version=4)
    names = set()
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for node in ast.walk(ast.parse(cell.source)):
            if isinstance(node, ast.Import):
                names.update((a.name, None) for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.update((node.module, a.name) for a in node.names)
    assert names
    for module, attr in sorted(names, key=str):
        mod = importlib.import_module(module)
        if attr is not None:
            assert hasattr(mod, attr) or importlib.util.find_spec(f"{module}.{attr}"), (
                f"{path.name}: from {module} import {attr}"
            )


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_tiny_version_runs(path, tmp_path, monkeypatch):
    from nbclient import NotebookClient

    monkeypatch.setenv("MOIM_ABLATION_TINY", "1")
    monkeypatch.setenv("MOIM_ABLATION_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(EXPERIMENTS)}}
    ).execute()
    outputs = "".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert "| PD replay (no policy) |" in outputs
    assert (tmp_path / "reward_ablations.png").exists()
    assert os.environ["MOIM_ABLATION_TINY"] == "1"
