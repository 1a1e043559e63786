"""kincal.plotting.tables: the one table helper of the book."""

from __future__ import annotations

import numpy as np
import pandas as pd

from kincal.plotting.tables import MISSING, clean, header, number, readable


def test_numbers_read_as_a_reader_expects():
    assert number(2573.0) == "2573" and number(10.0) == "10"  # not 2573.000000
    assert number(-0.0) == "0" and number(-1e-9, decimals=4) == "0.0000"  # no negative zero
    assert number(-0.0247) == "\u22120.0247"  # a true minus: adjacent negatives never run together
    assert number(29.999999999999996) == "30" and number(0.012345678) == "0.01235"
    assert number(float("nan")) == number(None) == MISSING == "—"
    assert number(0.1, decimals=4) == "0.1000"


def test_headers_are_words_with_units():
    assert header("val_rms_vs_truth_mm") == "validation RMS vs truth [mm]"
    assert header("mean_mm") == "mean [mm]"
    assert header("run time [s]") == "run time [s]"


def test_a_table_hides_a_bare_index_and_says_why_cells_are_missing():
    frame = pd.DataFrame({"mean_mm": [1.5, np.nan], "status": ["ok", "failed"]})
    html = readable(frame, missing="the trial failed").to_html()
    assert "mean [mm]" in html and "mean_mm" not in html
    assert "NaN" not in html and "nan" not in html and MISSING in html and "(—: the trial failed)" in html
    assert 'class="row_heading' not in html  # no 0..n-1 index
    assert "text-align: left" in html  # the text column; numbers are right-aligned by the book's CSS
    named = readable(frame.set_index("status")).to_html()
    assert 'class="row_heading' in named  # an index that means something is kept


def test_row_names_and_multiindex_columns_are_words_too():
    frame = pd.DataFrame({("ekf", "d_mm"): [1.0]}, index=["val_rms_mm"])
    html = readable(frame).to_html()
    assert "validation RMS [mm]" in html and "EKF" in html and "d [mm]" in html


def test_clean_matrices_have_no_negative_zero():
    printed = np.array2string(clean(np.array([[-1e-17, 1.0], [-0.0, -2.5]])))
    assert "-0." not in printed and "-2.5" in printed


def test_a_wide_table_is_split_with_its_index_and_leading_columns_repeated():
    frame = pd.DataFrame({"series": ["A", "C"], **{f"m{i}_mm": [1.0 * i, 2.0 * i] for i in range(7)}})
    tables = readable(frame, split=3, repeat=1, caption="Transfer")
    html = tables._repr_html_()
    assert len(tables.parts) == 3 and html.count("<table") == 3 and html.count(">series<") == 3
    assert html.count("Transfer") == 1  # the caption once, under the last part
    assert readable(frame, split=10).to_html().count("<table") == 1  # narrow enough: one table
