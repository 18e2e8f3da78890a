"""scripts/analysis.ipynb runs from top to bottom on the tiny data it makes itself, and is committed clean."""

from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "scripts" / "analysis.ipynb"


def test_notebook_is_committed_without_outputs():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)
    source = "\n".join(c.source for c in code)
    assert "@wp.kernel" not in source and "import warp" not in source  # public API only, no kernels


def test_notebook_runs_on_tiny_data(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    # a folder that holds nothing: the notebook makes its tiny data set
    monkeypatch.setenv("SHRINKWARP_NB_DATA", str(tmp_path / "nowhere"))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()
    text = "\n".join(out.get("text", "") for c in nb.cells if c.cell_type == "code" for out in c.outputs)
    assert "making tiny data" in text and "3 statistics files" in text
    assert "joint collapse" in text  # format_table of the rerun collapse
    images = sum("image/png" in out.get("data", {}) for c in nb.cells if c.cell_type == "code" for out in c.outputs)
    assert "no pattern" not in text  # the run file found from the statistics file's own record
    assert images >= 7  # curves, fig. 6, pattern, p(m), the two collapses and d_c(R)
