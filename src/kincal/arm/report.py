"""The result folder of a calibration: robot file, deviations, result.json, Markdown report, figures.

:func:`write_calibration_folder` writes, into a folder it is given (the
command line gives it a temporary folder that it renames at the end)::

    robot.toml          the calibrated robot (kincal-robot/2, usable again as ROBOT)
    deviations.csv      name, unit, status, estimate, std, merged_into, reason  [mm, rad]
    result.json         kincal-calibration/2: everything, machine-readable
    report.md           the human-readable report
    figures/delta_e.png, figures/parameters.png

Deterministic for fixed inputs (no dates, figures without metadata).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kincal import __version__
from kincal.calibration.alarms import verdict
from kincal.arm.result import ArmCalibration, noise_source_label
from kincal.io.csv import format_csv
from kincal.io.files import atomic_write
from kincal.io.json import dumps, to_jsonable
from kincal.formats.robot_file import robot_to_toml
from kincal.model.kinematics import compiled_kernel
from kincal.units import ANGLE_TO_RAD

FIGURES = ("figures/delta_e.png", "figures/parameters.png")
_DEG = 1.0 / ANGLE_TO_RAD["deg"]


def deviations_csv(arm: ArmCalibration) -> str:
    """``name,unit,status,estimate,std,merged_into,reason`` rows in mm and rad.

    ``status`` is ``identified``, ``merged`` (fixed at nominal, its deviation
    absorbed by ``merged_into``) or ``fixed``; ``std`` is empty when not identified.
    """
    return format_csv(["name", "unit", "status", "estimate", "std", "merged_into", "reason"],
                      ([row["name"], row["unit"], row["status"], repr(row["estimate"]),
                        "" if row["std"] is None else repr(row["std"]), " ".join(row["merged_into"]), row["reason"]]
                       for row in arm.parameter_rows()))


def result_document(arm: ArmCalibration, *, inputs: dict | None = None, seed=None) -> dict:
    """``result.json`` contents (JSON-ready)."""
    document = _document(arm.summary(), inputs, seed=seed)
    # The kinematics back-end the run used (KINCAL_KINEMATICS): the two agree to rounding, not bit for bit.
    document["kinematics_kernel"] = "numba" if compiled_kernel(arm.calibrated) is not None else "numpy"
    return document


def _document(summary: dict, inputs: dict | None, **extra) -> dict:
    return {**summary, "inputs": to_jsonable(inputs or {}), **extra, "kincal_version": __version__}


def _fmt(value, digits=4) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    return f"{value:.{digits}g}"


def _row(*cells) -> str:
    return "| " + " | ".join(map(str, cells)) + " |"


def _table(header, rows) -> list[str]:
    return [_row(*header), "|" + "---|" * len(header), *(_row(*cells) for cells in rows)]


def _stats(stats) -> list[str]:
    """Mean, RMS and max of an :func:`~kincal.analysis.metrics.error_statistics` dict, formatted."""
    return [_fmt(stats[k]) for k in ("mean", "rms", "max")]


_XYZ = ["| | x | y | z |", "|---|---|---|---|"]


def _display(value, unit):
    """(value, unit) for display: angles in degrees."""
    return (value * _DEG, "deg") if unit == "rad" else (value, unit)


_MODEL_LABELS = {"nominal": "nominal, as given", "registered": "nominal, registered base", "calibrated": "calibrated"}


def markdown_report(arm: ArmCalibration, *, inputs: dict | None = None, figures=FIGURES) -> str:
    """The Markdown report (see the book chapter "Calibrate your own arm", "Reading the report")."""
    sections = (_header(arm, inputs or {}), _headline(arm), alarm_lines(arm), _noise_section(arm),
                _position_section(arm, figures), _orientation_section(arm), _compliance_section(arm),
                _base_section(arm), _smr_section(arm), _parameter_section(arm, figures), _fixed_section(arm),
                _diagnostics_section(arm), _FILES)
    return "\n".join(line for section in sections for line in section)


def _header(arm: ArmCalibration, inputs: dict) -> list[str]:
    groups = {"dh": "DH deviations", "smr": "SMR (tool) offset", "base": "base frame"}
    lines = [f"# Calibration report: {arm.robot.name}", "",
             f"- robot: `{inputs.get('robot', arm.robot.name)}` ({arm.robot.convention} DH, {arm.robot.n_joints} joints)"
             + (f"; {arm.description['note']}" if arm.description else ""),
             f"- identification: `{arm.identification_source}` ({len(arm.delta_e['identification']['calibrated'])} poses)"]
    if arm.validation_source is not None:
        lines.append(f"- validation: `{arm.validation_source}` ({len(arm.delta_e['validation']['calibrated'])} poses)")
    else:
        lines.append("- validation: none (the errors below are on the identification poses only, which flatters)")
    return lines + [f"- method: `{arm.result.method}`, groups: {', '.join(groups[g] for g in arm.groups)}",
                    f"- parameters: {int(arm.selection.selected.sum())} identified, {len(arm.selection.fixed)} fixed "
                    f"or merged (of {len(arm.result.names)})", ""]


def _headline(arm: ArmCalibration) -> list[str]:
    main = "validation" if "validation" in arm.errors else "identification"
    before_key = "registered" if "registered" in arm.errors[main] else "nominal"
    before = arm.errors[main][before_key]["measured"]["rms"]
    after = arm.errors[main]["calibrated"]["measured"]["rms"]
    lines = [f"**{main.capitalize()} RMS position error: {_fmt(before)} mm before, {_fmt(after)} mm after "
             "calibration**" + (f" (noise floor {_fmt(arm.noise_floor['rms_vs_measured_mm'])} mm)."
                               if arm.noise_floor else ".")]
    if before_key == "registered":
        lines.append(f"Before, as given (the robot file's base frame): "
                     f"{_fmt(arm.errors[main]['nominal']['measured']['rms'])} mm; after the closed-form registration "
                     f"of the base frame: {_fmt(before)} mm.")
    return lines + [""]


def _noise_section(arm: ArmCalibration) -> list[str]:
    if not arm.noise:
        return []
    n = arm.noise
    lines = ["## Measurement noise", "",
             f"Assumed σ {_fmt(n['assumed_std_mm'])} mm per axis ({noise_source_label(n['source'])}); estimated from "
             f"the identification residuals {_fmt(n['estimated_std_mm'])} mm (ratio {_fmt(n['ratio'], 3)}, residual σ "
             "of the least-squares fit of the identified parameters, sqrt(RSS / (3M − p))). The noise floor below is "
             "computed at the estimated level.", ""]
    return lines + ([n["consequence"], ""] if n.get("consequence") else [])


def _position_section(arm: ArmCalibration, figures) -> list[str]:
    lines = ["## Position errors (III.24)", "", "Δe = ‖predicted − measured‖ per pose [mm], in the tracker frame.", "",
             *_table(("set", "model", "reference", "mean", "RMS", "max"),
                     ([set_name, _MODEL_LABELS[model], ref, *_stats(stats)] for set_name, block in arm.errors.items()
                      for model, refs in block.items() for ref, stats in refs.items())), ""]
    if arm.noise_floor:
        f = arm.noise_floor
        lines += [f"Noise floor of the identified set (σ = {_fmt(f['measurement_std_mm'])} mm per axis, estimated): "
                  f"validation RMS {_fmt(f['rms_vs_measured_mm'])} mm against measurements, "
                  f"{_fmt(f['rms_vs_truth_mm'])} mm against the true positions (at the assumed σ = "
                  f"{_fmt(f['assumed_std_mm'])} mm: {_fmt(f['at_assumed']['rms_vs_measured_mm'])} mm). A calibrated "
                  "RMS near it means the data are explained down to the noise; well above it means a model error "
                  "(wrong robot file, joint offsets, compliance).", ""]
    if figures and "figures/delta_e.png" in figures:
        lines += ["![Δe per pose](figures/delta_e.png)", ""]
    return lines


def _base_section(arm: ArmCalibration) -> list[str]:
    if arm.base is None:
        return []
    b = arm.base
    lines = ["## Base frame (tracker → robot base)", ""]
    if arm.registration is not None:
        lines += [f"Initial guess: closed-form registration of the nominal SMR positions onto the measured ones, "
                  f"residual RMS {_fmt(arm.registration['rms_mm'])} mm (max {_fmt(arm.registration['max_mm'])} mm).", ""]
    ts, rs = b.get("translation_std_mm"), b.get("rotation_std_deg")
    lines += [*_XYZ, _row("translation [mm]", *(f"{v:.4f}" for v in b["translation_mm"]))]
    if ts is not None:
        lines.append(_row("σ [mm]", *(_fmt(v, 2) for v in ts)))
    lines.append(_row("roll, pitch, yaw [deg]", *(f"{v:.5f}" for v in b["rpy_deg"])))
    if rs is not None:
        lines.append(_row("σ about tracker x, y, z [deg]", *(_fmt(v, 2) for v in rs)))
    lines += ["", f"Rotation convention: {b['rpy_convention']}. The base frame absorbs the deviations of the DH "
              "parameters merged into it (see below): it is the frame the calibrated DH table needs, which differs "
              "from the mechanical base by those deviations.", "", "```", "tracker_T_base ="]
    lines += ["  [" + ", ".join(f"{v: .9f}" for v in row) + "]" for row in np.asarray(b["tracker_T_base"])]
    return lines + ["```", ""]


def _smr_section(arm: ArmCalibration) -> list[str]:
    if arm.smr is None:
        return []
    s = arm.smr
    lines = ["## SMR (tool) offset in the flange frame", "", *_XYZ,
             _row("nominal [mm]", *(f"{v:.4f}" for v in s["nominal_mm"])),
             _row("calibrated [mm]", *(f"{v:.4f}" for v in s["calibrated_mm"]))]
    if s["std_mm"] is not None:
        lines.append(_row("σ [mm]", *(_fmt(v, 2) for v in s["std_mm"])))
    return lines + [""]


def _parameter_section(arm: ArmCalibration, figures) -> list[str]:
    lines = ["## Identified parameters", "",
             "Deviations from the start model (the robot file's nominal values; base_* relative to the registered "
             "frame); σ from the method's covariance.", "",
             "| parameter | deviation | σ | unit | |", "|---|---|---|---|---|",
             *(_row(*_parameter_cells(row)) for row in arm.parameter_rows() if row["status"] == "identified"), ""]
    if figures and "figures/parameters.png" in figures:
        lines += ["![Identified parameters](figures/parameters.png)", ""]
    return lines


_FIXED_STATUS = {"merged": "merged", "no effect": "fixed (no effect)", "excluded": "fixed (excluded)"}


def _parameter_cells(row) -> list:
    value, unit = _display(row["estimate"], row["unit"])
    std = None if row["std"] is None else _display(row["std"], row["unit"])[0]
    return [row["name"], f"{value:.5g}", _fmt(std, 2), unit, "" if not std else f"{abs(value) / std:.0f} σ"]


def _fixed_section(arm: ArmCalibration) -> list[str]:
    lines = ["## Fixed and merged parameters", ""]
    fixed = arm.selection.fixed
    if not fixed:
        return lines + ["None: every candidate parameter is identifiable from these poses.", ""]
    lines += ["Chosen by QR with column pivoting of the column-scaled identification Jacobian (III.7) at the "
              "start, group by group (base frame first, then the SMR offset, then the DH table). A merged "
              "parameter keeps its nominal value; the combination shown moves no measured point, so its "
              "deviation is absorbed by the parameters it names — their estimates are combinations.", "",
              *_table(("parameter", "status", "dependent combination (moves no point)", "absorbed by"),
                      ([f.name, _FIXED_STATUS[f.kind], f.combination or "–", ", ".join(f.partners) or "–"]
                       for f in fixed)), ""]
    n_selected = int(arm.selection.selected.sum())
    if arm.selection.rank != n_selected:
        lines += [f"Warning: the SVD rank ({arm.selection.rank}) differs from the number selected "
                  f"({n_selected}); a direction sits at the rank tolerance.", ""]
    return lines


def _diagnostics_section(arm: ArmCalibration) -> list[str]:
    diag, r = arm.result.diagnostics, arm.result
    lines = ["## Method diagnostics", ""]
    if diag.convergence is not None:
        lines.append("- convergence: " + ", ".join(f"{k} = {v}" for k, v in diag.convergence.as_dict().items()
                                                   if not isinstance(v, (list, dict))))
    ident = diag.identifiability
    if ident is not None:
        lines.append(f"- identified set: rank {ident.rank} of {ident.n_params}, "
                     f"condition number {_fmt(ident.condition_number, 3)} (column-scaled)")
        weakest = ident.weakest_direction()
        if weakest:
            lines.append(f"- weakest identifiable direction: {weakest}")
    lines += [f"- warning: {warning}" for warning in diag.warnings]
    lines.append(f"- run time: {r.run_time_s:.3g} s (identification), stages: "
                 + ", ".join(f"{k} {v:.2g} s" for k, v in arm.timings.items()))
    return lines


_FILES = ("", "## Files", "",
          "- `robot.toml`: the calibrated robot, same schema as the input; use it as ROBOT.",
          "- `deviations.csv`: every parameter with status, estimate and σ [mm, rad].",
          "- `result.json`: everything above, machine-readable.", "")


def alarm_lines(arm: ArmCalibration) -> list[str]:
    """The report's "Alarms" section (see :mod:`kincal.calibration.alarms`)."""
    if not arm.alarms:
        return ["## Alarms", "", "None: the result passed every self-check (fit not worse than the start, convergence, "
                "particle cloud, conditioning, physical bounds on σ and deviations, residual against the noise model, "
                "measurement spread).", ""]
    return ["## Alarms", "", f"**{verdict(arm.alarms)}** (`kincal calibrate --strict` exits with code 3).", "",
            *(f"- **{a.code}**: {a.message}" for a in arm.alarms), ""]


def write_figures(arm: ArmCalibration, folder) -> list[Path]:
    """Write the two report figures into ``folder/figures`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from kincal.plotting import save_figure
    from kincal.plotting.calibration import plot_delta_e, plot_parameters

    folder = Path(folder)
    written = []
    sets = list(arm.delta_e)
    fig, axes = plt.subplots(len(sets), 1, figsize=(7.0, 3.0 * len(sets)), squeeze=False, layout="constrained")
    for ax, name in zip(axes[:, 0], sets):
        floor = arm.noise_floor["rms_vs_measured_mm"] if (name == "validation" and arm.noise_floor) else None
        plot_delta_e(arm.delta_e[name], noise_floor_mm=floor, title=f"{name} set", ax=ax)
    written += save_figure(fig, folder / "figures" / "delta_e.png", formats=("png",))
    plt.close(fig)
    fig = plot_parameters(arm.parameter_rows())
    written += save_figure(fig, folder / "figures" / "parameters.png", formats=("png",))
    plt.close(fig)
    return written


def write_calibration_folder(arm: ArmCalibration, folder, *, inputs: dict | None = None, seed=None,
                             figures: bool = True, progress=None) -> list[Path]:
    """Write every output file of a calibration into an existing ``folder``.

    Parameters
    ----------
    arm : ArmCalibration
    folder : str or os.PathLike
        Existing (normally temporary, empty) folder.
    inputs : dict, optional
        Input paths recorded in result.json and the report (``robot``,
        ``identification``, ``validation``).
    seed : int, optional
    figures : bool
        Write the PNG figures (and link them from the report).
    progress : callable(str), optional

    Returns
    -------
    list of pathlib.Path
        Files written.
    """
    say = progress or (lambda message: None)
    say("writing: robot.toml, deviations.csv, result.json")
    written = _write(folder, {"robot.toml": robot_to_toml(arm.calibrated), "deviations.csv": deviations_csv(arm),
                              "result.json": dumps(result_document(arm, inputs=inputs, seed=seed), indent=2) + "\n"})
    if figures:
        say("writing: figures")
        written += write_figures(arm, folder)
    say("writing: report.md")
    return written + _write(folder, {"report.md": markdown_report(arm, inputs=inputs,
                                                                  figures=FIGURES if figures else ())})


def _write(folder, texts: dict) -> list[Path]:
    """Write ``{name: text}`` into ``folder`` (atomically, file by file); the paths."""
    for name, text in texts.items():
        atomic_write(Path(folder) / name, text)
    return [Path(folder) / name for name in texts]


def _orientation_section(arm: ArmCalibration) -> list[str]:
    if not arm.orientation_errors:
        return []
    oe = arm.orientation_errors
    lines = ["## Orientation errors", "",
             "Angle between the predicted and the measured probe frame per pose [deg], tracker frame. A model "
             "whose probe orientation was not identified (positions only) has it fitted in closed form on the "
             "identification poses: " + "; ".join(f"{_MODEL_LABELS[k]}: {v}" for k, v in oe["tool_rotation_source"].items())
             + ".", "", *_table(("set", "model", "mean", "RMS", "max"),
                                ([set_name, _MODEL_LABELS[model], *_stats(stats)] for set_name in ("identification", "validation")
                                 for model, stats in oe.get(set_name, {}).items())), ""]
    if oe.get("note"):
        lines += [f"Note: {oe['note']}.", ""]
    fp = arm.full_pose
    if fp and fp.get("used"):
        vc = fp["variance_components"]
        gained = ", ".join(fp["identifiable_only_with_orientations"]) or "none"
        lines += ["## Full-pose identification", "",
                  f"Identified from positions and orientations. Parameters identifiable only with the orientations: "
                  f"{gained}. Probe frame in the flange frame: rpy "
                  + ", ".join(f"{v:.4f}" for v in fp["tool_rpy_deg"]) + " deg.",
                  "",
                  f"Weights: per-point σ from the file (positions: {fp['per_point_std_from_file']['position']}, "
                  f"orientations: {fp['per_point_std_from_file']['orientation']}; median "
                  f"{_fmt(fp['median_point_std']['position_mm'])} mm, "
                  f"{_fmt(fp['median_point_std']['orientation_deg'])} deg) plus an estimated extra σ per group "
                  f"(τ = {_fmt(vc['tau_position_mm'])} mm, "
                  f"{_fmt(vc['tau_orientation_deg']) if vc['tau_orientation_deg'] is not None else '—'} deg): "
                  "what the geometric model leaves, far above the tracker's own noise.", ""]
    return lines


def _compliance_section(arm: ArmCalibration) -> list[str]:
    info = (arm.full_pose or {}).get("compliance")
    if not info:
        return []
    rows = ([f"q{j}", *(_fmt(info[k][f"q{j}"]) for k in ("k_rad_per_m", "k_std_rad_per_m", "max_deflection_deg"))]
            for j in info["joints"])
    return ["## Gravity compliance", "",
            "Joint deflection δq_j = k_j g_j(q), g_j the lever [m] of a unit weight at the flange about joint j. "
            "The errors above evaluate the calibrated arm at the deflected joints; `robot.toml` holds the "
            "compliance too (`[compliance]`), and every command that reads it (`fk`, `simulate`, `plan`, "
            "`compensate`, `validate`) applies it.", "",
            *_table(("joint", "k [rad/m]", "σ [rad/m]", "largest deflection [deg]"), rows), ""]


def validation_report(check, *, inputs: dict | None = None) -> str:
    """``report.md`` of ``kincal validate`` (an :class:`~kincal.arm.workflow.ArmValidation`)."""
    inputs = inputs or {}
    block = check.errors["validation"]
    labels = {"calibrated": "robot as saved", "base_refitted": "base frame re-fitted to these data"}
    lines = [f"# Validation of {check.robot.name}", "",
             f"- robot: `{inputs.get('robot', check.robot.name)}`"
             + (f", gravity compliance of joints {', '.join(map(str, check.robot.compliance))} applied"
                if check.robot.compliance else ""),
             f"- measurements: `{check.source}` ({block['calibrated']['measured']['n']} poses)",
             f"- re-fitted: {', '.join(check.groups) or 'nothing (the robot as saved)'}", "",
             "## Position errors", "", "Δe = |predicted − measured| per pose [mm], tracker frame.", "",
             *_table(("model", "mean", "RMS", "max"),
                     ([labels.get(key, key), *_stats(stats["measured"])] for key, stats in block.items()))]
    f = check.frame
    lines += ["", "## Frame check", "",
              f"The best rigid fit of the saved robot's predictions onto these data shifts them by "
              f"{_fmt(f['shift_mm'])} mm (at their centroid) and turns them by {_fmt(f['rotation_deg'])} deg; "
              f"it takes the RMS from {_fmt(f['rms_mm'])} to {_fmt(f['rms_after_fit_mm'])} mm (ratio "
              f"{_fmt(f['ratio'], 3)}). A ratio far below 1 means the data are in another frame than the "
              "robot's base (tracker moved): `--identify base` re-fits it.", ""]
    if check.base is not None:
        b = check.base
        lines += ["## Re-fitted base frame", "",
                  f"- translation [mm]: {', '.join(_fmt(v) for v in b['translation_mm'])}",
                  f"- rpy [deg]: {', '.join(_fmt(v) for v in b['rpy_deg'])} ({b['rpy_convention']})",
                  f"- change from the saved base: {_fmt(b['shift_at_centroid_mm'])} mm at the poses' centroid, "
                  f"{_fmt(b['rotation_change_deg'])} deg", ""]
    if check.orientation_errors:
        lines += ["## Orientation errors", "", check.orientation_errors["note"] + ".", "",
                  *_table(("model", "mean [deg]", "RMS [deg]", "max [deg]"),
                          ([labels.get(key, key), *_stats(stats)]
                           for key, stats in check.orientation_errors["validation"].items())), ""]
    lines += ["## Alarms", ""]
    if check.alarms:
        lines += [f"- **{a.code}**: {a.message}" for a in check.alarms]
    else:
        lines.append("None (frame check, measurement spread).")
    lines.append("")
    return "\n".join(lines)


def write_validation_folder(check, folder, *, inputs: dict | None = None) -> list[Path]:
    """Write ``result.json`` and ``report.md`` of ``kincal validate`` into ``folder`` (which exists)."""
    return _write(folder, {"result.json": dumps(_document(check.summary(), inputs), indent=2) + "\n",
                           "report.md": validation_report(check, inputs=inputs)})
