"""Atomic writes: the target appears whole or not at all, with no temporary file left."""

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lonplan.io.atomic import write_png_atomic


def test_png_is_written_whole_and_leaves_no_temporary_file(tmp_path):
    fig = Figure(figsize=(2, 2))
    FigureCanvasAgg(fig)
    fig.subplots().plot([0, 1], [1, 0])
    path = write_png_atomic(fig, tmp_path / "sub" / "f.png", dpi=50, facecolor="white")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in path.parent.iterdir()] == ["f.png"]
    with pytest.raises(TypeError):  # a failed savefig leaves the old file and no temporary one
        write_png_atomic(fig, path, dpi=50, no_such_argument=1)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in path.parent.iterdir()] == ["f.png"]
