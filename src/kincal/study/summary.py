"""Tables of a study: floor ratios, failures, run times.

Every function takes the DataFrame of :func:`~kincal.study.engine.run_study`
(one row per trial) and returns a DataFrame.  Statistics of a metric are
computed over the successful trials (``status == "ok"``); failures are
counted separately so a method cannot look good by failing.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def noise_name(spec: str) -> str:
    """The short name of a noise spec, for table headers: ``"student-t:0.01:3"`` → ``"student-t"``."""
    return str(spec).split(":", 1)[0]


def _with_noise_name(frame):
    frame = frame.copy()
    frame["noise_model"] = frame["noise"].map(noise_name)
    return frame


def in_order(values) -> list:
    """The distinct ``values`` in first-appearance order (the design's order)."""
    return list(dict.fromkeys(values))


def metric_summary(frame, value: str = "ratio_vs_truth", by=("label", "truth", "noise_model")):
    """Median, quartiles, IQR and counts of ``value`` per group.

    Parameters
    ----------
    frame : pandas.DataFrame
        A study table.
    value : str
        Metric column (default: validation RMS of Δe vs truth over the floor).
    by : sequence of str
        Grouping columns (``noise_model`` is the noise spec's model name).

    Returns
    -------
    pandas.DataFrame
        Index ``by``; columns ``median, q25, q75, iqr, n_ok, n_failed``.
    """
    frame = _with_noise_name(frame)
    rows = []
    for keys, group in frame.groupby(list(by), sort=False):
        ok = group.loc[group["status"] == "ok", value].astype(float)
        ok = ok[np.isfinite(ok)]
        q25, med, q75 = (np.quantile(ok, [0.25, 0.5, 0.75]) if len(ok) else (np.nan,) * 3)
        rows.append(dict(zip(by, keys if isinstance(keys, tuple) else (keys,)),
                         median=float(med), q25=float(q25), q75=float(q75), iqr=float(q75 - q25),
                         n_ok=int(len(ok)), n_failed=int((group["status"] != "ok").sum())))
    return pd.DataFrame(rows).set_index(list(by))


def quartile_text(median, q25, q75, digits=3) -> str:
    """``"median [q25, q75]"`` to ``digits`` significant digits, ``"—"`` for a NaN median."""
    if not np.isfinite(median):
        return "—"
    return f"{median:.{digits}g} [{q25:.{digits}g}, {q75:.{digits}g}]"


def ratio_table(frame, value: str = "ratio_vs_truth", digits: int = 3):
    """Methods × (truth, noise model): ``"median [q25, q75]"`` of ``value``, for display."""
    stats = metric_summary(frame, value)
    frame = _with_noise_name(frame)
    table = stats.apply(lambda r: quartile_text(r["median"], r["q25"], r["q75"], digits), axis=1).unstack(["truth", "noise_model"])
    columns = [(t, n) for t in in_order(frame["truth"]) for n in in_order(frame["noise_model"]) if (t, n) in table.columns]
    return table.reindex(index=in_order(frame["label"]), columns=columns)


def failure_table(frame):
    """Methods × (truth, noise model): number of trials that did not finish ``"ok"`` (of how many)."""
    frame = _with_noise_name(frame)
    failed = (frame["status"] != "ok").groupby([frame["label"], frame["truth"], frame["noise_model"]], sort=False).sum()
    table = failed.unstack(["truth", "noise_model"]).fillna(0).astype(int)
    table[("all", "failed")] = table.sum(axis=1)
    table[("all", "trials")] = frame.groupby("label", sort=False).size()
    return table.reindex(index=in_order(frame["label"]))


def failure_messages(frame, limit: int = 3):
    """Distinct failure messages per method (first ``limit``), with their counts."""
    counts = frame[frame["status"] != "ok"].groupby(["label", "error"], sort=False).size()
    return counts.rename("count").reset_index().groupby("label", sort=False).head(limit).reset_index(drop=True)


def runtime_table(frame):
    """Per method: median and IQR of the calibration run time [s], and its total [s]."""
    stats = metric_summary(frame, "run_time_s", by=("label",))
    total = frame.groupby("label", sort=False)["trial_time_s"].sum()
    out = stats[["median", "q25", "q75"]].rename(columns=lambda c: f"run time {c} [s]")
    out["trial time total [s]"] = total
    return out


def pose_table(frame, value: str = "val_rms_vs_truth_mm"):
    """Methods × n_identification: median ``value`` (pose sub-study)."""
    stats = metric_summary(frame, value, by=("label", "truth", "n_identification"))
    return stats["median"].unstack("n_identification")


def median_ratio(frame, label: str, *, noise: str | None = "gaussian", value: str = "ratio_vs_truth") -> float:
    """Median of ``value`` over the successful trials of one method (NaN when there are none).

    Parameters
    ----------
    frame : pandas.DataFrame
        A study table (e.g. the ``main`` sub-study).
    label : str
        Method variant (``"ekf-memoir"``...).
    noise : str or None
        Noise model name (:func:`noise_name`: ``"gaussian"``, ``"student-t"``...); None: every model.
    value : str
        Metric column (default: validation RMS of Δe vs truth over the noise floor, dimensionless).

    Returns
    -------
    float
    """
    selected = (frame["label"] == label) & (frame["status"] == "ok")
    if noise is not None:
        selected &= frame["noise"].map(noise_name) == noise
    values = frame.loc[selected, value]
    return float(values.median()) if len(values) else float("nan")


def warned_percent(frame, label: str, word: str) -> float:
    """Percentage of the trials of method ``label`` that raised a warning containing ``word`` (NaN if none ran).

    Parameters
    ----------
    frame : pandas.DataFrame
        A study table; its ``warnings`` column holds each trial's warning texts.
    label : str
        Method variant.
    word : str
        Text looked for in the warnings (e.g. ``"collapse"``, the particle filter's).

    Returns
    -------
    float
        In percent [%].
    """
    warnings = frame.loc[frame["label"] == label, "warnings"]
    if not len(warnings):
        return float("nan")
    return 100.0 * float(warnings.map(lambda texts: any(word in text for text in texts)).mean())
