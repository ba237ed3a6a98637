"""docs/python.ipynb runs end to end (its cells assert Table 1's figures and the search's gain)."""

import nbformat
from nbclient import NotebookClient

from conftest import REPO


def test_the_notebook_runs_end_to_end():
    path = REPO / "docs" / "python.ipynb"
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    printed = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "% of A (from 45.4" in printed, printed
