"""kincal.plotting.save_figure: atomic writes with ordinary file permissions."""

import os
import stat

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from kincal.plotting import save_figure  # noqa: E402


def test_figures_get_the_permissions_of_ordinary_files(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    old = os.umask(0o022)
    try:
        written = save_figure(fig, tmp_path / "figure", formats=("png", "svg"))
        (tmp_path / "table.csv").write_text("a\n1\n")
    finally:
        os.umask(old)
        plt.close(fig)
    csv_mode = stat.S_IMODE((tmp_path / "table.csv").stat().st_mode)
    assert [stat.S_IMODE(p.stat().st_mode) for p in written] == [csv_mode, csv_mode] == [0o644, 0o644]
    assert not list(tmp_path.glob(".*")), "no temporary file left behind"
