"""Every notebook runs top to bottom in a real Jupyter kernel (issue 14)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


# identification last: it fits the demo's example, whose compiled programs the demo test
# (test_cli.py, started at the same time on the other worker) leaves in the disk cache
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"),
                   key=lambda p: (p.stem == "identification", p.name))


# the design tutorials run minutes of maps, studies and shocks, and the rotor–bearing one
# compiles the 6-d clearance engine: the slow set runs them
_SLOW = {"design", "transients", "diagnosis", "geometry", "continuation",
         "bearings_with_clearance"}


@pytest.mark.parametrize("nb", [pytest.param(p, marks=pytest.mark.slow) if p.stem in _SLOW else p
                                for p in NOTEBOOKS], ids=lambda p: p.name)
def test_notebook_runs_in_a_jupyter_kernel(nb, tmp_path):
    """Each notebook, top to bottom, in a real kernel (nbclient + ipykernel), as a user runs
    it; stored without outputs."""
    import nbformat
    from nbclient import NotebookClient

    book = nbformat.read(nb, as_version=4)
    assert all(not c.get("outputs") for c in book.cells if c.cell_type == "code"), \
        f"{nb.name} is stored with outputs"
    NotebookClient(book, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()  # raises on any error
    outputs = [o for c in book.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    if "plt." in "".join(c.source for c in book.cells if c.cell_type == "code"):
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{nb.name} drew no figure"


def test_every_capability_has_a_notebook():
    names = {p.stem for p in NOTEBOOKS}
    assert {"quickstart", "sections", "bifurcation", "basins", "stability", "continuation",
            "identification", "forced", "geometry", "design", "transients", "diagnosis"} <= names
