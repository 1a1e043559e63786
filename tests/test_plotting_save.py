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


def test_enlarge_text_makes_the_smallest_text_caption_sized_at_the_displayed_width():
    from kincal.plotting import enlarge_text

    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.0), dpi=100)
    for ax in axes:
        ax.plot([0, 1], [0, 1], label="a line")
        ax.set_xlabel("x [mm]", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.legend(fontsize=7)
    fig.suptitle("a long figure title " * 6)
    factor = enlarge_text(fig, column_px=672, min_text_px=14)
    fig.canvas.draw()
    shown_in = max(11.0, fig.get_tightbbox(fig.canvas.get_renderer()).width)
    px_per_pt = min(100, 672 / shown_in) / 72
    legend = axes[0].get_legend().get_texts()[0].get_fontsize()
    assert factor > 1 and legend * px_per_pt >= 14 - 1e-6  # the smallest text is at least 14 px as shown
    assert abs(axes[0].xaxis.label.get_fontsize() - 9 * factor) < 1e-9  # the others keep their proportions
    assert abs(axes[0].get_xticklabels()[0].get_fontsize() - 8 * factor) < 1e-9
    assert enlarge_text(fig, column_px=672, min_text_px=14) == 1.0  # already large enough: unchanged
    plt.close(fig)
