"""Write the student notebooks of ``exercises/`` from the reference solutions.

Usage (from the repository root): ``python -m kincal.exercises.build_notebooks [OUT_DIR]`` (default
``exercises``). Each stub has the signature and docstring of its solution and raises
``NotImplementedError``; the tests check that the committed notebooks match. Re-run it after editing
a solution's signature or docstring, then ``python tools/clear_notebooks.py exercises/*.ipynb``.
"""

from __future__ import annotations

import inspect
import json
import re
import sys
import textwrap
from pathlib import Path

from kincal.exercises import EXERCISES, NOTEBOOKS, exercises_for


def md(text, **meta):
    return {"cell_type": "markdown", "metadata": meta, "source": textwrap.dedent(text).strip("\n").splitlines(keepends=True)}


def code(text, tags=()):
    meta = {"tags": list(tags)} if tags else {}
    return {"cell_type": "code", "execution_count": None, "metadata": meta, "outputs": [],
            "source": textwrap.dedent(text).strip("\n").splitlines(keepends=True)}


def stub(name: str) -> str:
    """Source of the stub of exercise function ``name``: the solution's signature and docstring."""
    solution = EXERCISES[name].solution
    doc = "\n".join(("    " + line) if line else "" for line in inspect.getdoc(solution).splitlines())
    return (f'def {name}{inspect.signature(solution)}:\n    """{doc.lstrip()}\n    """\n'
            f'    raise NotImplementedError("{name}: replace this line with your code")\n')


TITLES = {1: ("Exercises 1 — DH modelling", "01_dh"), 2: ("Exercises 2 — Kalman filters", "02_kalman"),
          3: ("Exercises 3 — Particle filters", "03_particles"), 4: ("Exercises 4 — The RS10N experiments", "04_experiments"),
          5: ("Exercises 5 — Identifiability and pose selection", "05_identifiability"),
          6: ("Exercises 6 — Monte Carlo verdicts", "06_monte_carlo"),
          7: ("Exercises 7 — Calibrating a real arm", "07_real_arm"),
          8: ("Exercises 8 — From calibration to the shop floor", "08_shop_floor")}

PROSE = {
"craig_link_transform": """Write the modified (Craig) link transform (III.1) of the memoir's Table 2,
$A_i = \\mathrm{Rot}_x(\\alpha_{i-1})\\,\\mathrm{Trans}_x(a_{i-1})\\,\\mathrm{Rot}_z(\\theta_i)\\,\\mathrm{Trans}_z(d_i)$,
as one explicit 4×4 matrix (multiply the four elementary transforms out by hand first).""",
"standard_dh_transform": """Write the standard (distal) link transform (I.3)/(I.4),
$T = \\mathrm{Rot}_z(\\theta_i)\\,\\mathrm{Trans}_z(d_i)\\,\\mathrm{Trans}_x(a_i)\\,\\mathrm{Rot}_x(\\alpha_i)$.
Careful: the matrix printed as (I.4) in the memoir has a misprint — find it.""",
"jacobian_columns": """Build the columns $\\partial p/\\partial\\theta_i$ and $\\partial p/\\partial d_i$ of the
identification Jacobian (III.7) at M poses, from the DH frames and the SMR positions. Frames of the RS10N:
`frames = joint_frames(rs10n(), q)`, SMR positions `p = smr_positions(rs10n(), q)` (see the cell after the check).""",
"kalman_gain": """Compute the Kalman gain (III.10), $K = P H^\\top (H P H^\\top + R)^{-1}$ (the memoir writes J for H), **without** forming an
inverse: solve a linear system instead (the checker reads your code).""",
"joseph_update": """Write the Joseph-form covariance update $P^+ = (I - KH)P(I - KH)^\\top + K R K^\\top$, and
return it exactly symmetric. It must be right for *any* gain $K$, not only the optimal one.""",
"ekf_update": """One EKF measurement update (III.10)–(III.12): gain, mean, Joseph-form covariance. You may call
your `kalman_gain` and `joseph_update`. Mind the memoir's (II.16): the innovation is $z - h(\\hat x)$, not $z - H\\hat x$.""",
"ukf_weights": """The weights of the scaled unscented transform (after (II.26)):
$\\lambda = \\alpha^2(L+\\kappa) - L$, $W_0^{(m)} = \\lambda/(L+\\lambda)$,
$W_0^{(c)} = \\lambda/(L+\\lambda) + 1 - \\alpha^2 + \\beta$, $W_j = 1/(2(L+\\lambda))$ for $j = 1 \\dots 2L$.""",
"systematic_resample": """Systematic resampling (Kitagawa 1996) with the uniform draw `u` passed in, so the result
is deterministic: positions $(k + u)/N$, $k = 0 \\dots N-1$, compared with the cumulative weights.""",
"ess_from_log_weights": """The effective sample size $1/\\sum_i w_i^2$ of normalised weights, computed from
*unnormalised log-weights*. The checker feeds log-likelihoods near $-10^4$ and $+10^3$: `np.exp` alone will not do.""",
"next_temperature": """One step of adaptive tempering: find by bisection the increment $\\delta$ such that the ESS of
the weights $\\exp(\\delta\\,\\ell_i)$ is `target_ess_fraction`·N, and return `current + δ` (or exactly 1.0 if the
whole remaining step keeps the ESS above target). You may call your `ess_from_log_weights` (paste it here).""",
"independent_mh_log_acceptance": """The SMC sampler of the book page *A fast SMC sampler* moves its particles with an
*independent* Metropolis–Hastings kernel: candidates $x' \\sim q = \\mathcal N(\\mu, \\Sigma)$ (the Laplace
approximation), whatever the current particle $x$. Return, for every particle, the log acceptance probability
$\\log\\alpha = \\min\\bigl(0,\\ \\log\\pi(x') - \\log\\pi(x) + \\log q(x) - \\log q(x')\\bigr)$, computed in logs
(the checker feeds log targets near $-10^4$, $+10^3$ and $-\\infty$).""",
"dls_step": """A controller reaches a Cartesian target by iterating small joint steps. Write one damped-least-squares
(Levenberg–Marquardt) step for M configurations at once:
$\\Delta q = J^\\top (J J^\\top + \\lambda^2 I)^{-1} e$, which minimises $|J\\Delta q - e|^2 + \\lambda^2|\\Delta q|^2$
(no Python loop over configurations: `np.linalg.solve` is batched). The checker includes a singular Jacobian.""",
"predicted_rms": """Before measuring anything: how good can a calibration from these poses be? Predict the validation
RMS error of a least-squares calibration with tracker noise σ per axis,
$\\sqrt{\\sigma^2 \\operatorname{tr}(\\sum_k J^v_k F^+ J^{v\\top}_k)/M_v}$, $F = \\sum_k J_k^\\top J_k$, with the
pseudo-inverse on the identifiable subspace (the RS10N's $F$ is singular).""",
"corrected_target": """The controller only knows the nominal model. For each target, find joints `q_calibrated` that put
the *calibrated* arm's tool point on the target (iterate your `dls_step` from `q_nominal`, small damping), and return
them with the corrected target: the *nominal* tool point at `q_calibrated`, which the controller's own inverse
kinematics turns into `q_calibrated`. It may call your `dls_step` from the cell above.""",
"delta_e_statistics": """The statistics of the position errors $\\Delta e_k = \\sqrt{\\Delta x^2 + \\Delta y^2 +
\\Delta z^2}$ (III.24) between predicted and measured SMR positions: mean, RMS, max and standard deviation.""",
"noise_floor_ratio": """How far is a calibration from the best any unbiased estimator could do? Compute the
Cramér–Rao noise floor $\\sqrt{\\operatorname{tr}(\\sum_k J^v_k C J^{v\\top}_k)/M_v}$ with
$C = (\\sum_k J_k^\\top R^{-1} J_k)^{-1}$, and return observed RMS / floor.""",
"null_direction": """The stacked identification Jacobian (III.7) of the RS10N has rank 23, not 24: one combination
of deviations moves no measured point. Return that direction as a unit vector $x$ with $Jx = 0$ (either sign), from
the SVD of the stacked $3M \\times p$ Jacobian. Then name it: which parameters does it mix, and why?""",
"greedy_d_optimal": """Choose $n$ informative poses among $N$ candidates, greedily: start from $F = \\delta I$, and at
each step add the candidate $c$ (not yet chosen) that maximises $\\log\\det(F + A_c^\\top A_c)$, then
$F \\leftarrow F + A_c^\\top A_c$. Return the indexes in the order picked.""",
"sign_test": """Two methods calibrated the same $n$ simulated campaigns. Is method `a` better (lower validation RMS)?
Count the pairs where $a_i < b_i$, drop the ties, and return the exact one-sided p-value
$P(X \\ge n_\\text{lower})$, $X \\sim \\text{Binomial}(n_\\text{decided}, 1/2)$.""",
"bootstrap_ratio_interval": """How sure is the median ratio $a/b$ of two methods? A percentile bootstrap 95 % interval:
resample the pairs with replacement (all indexes at once, `default_rng(seed).integers(0, n, size=(n_boot, n))`),
take the median of $\\log(a/b)$ of each resample, and return exp of the 2.5 % and 97.5 % quantiles.""",
"register_base": """A laser tracker measures the SMR in its own frame. Find the rigid transform
${}^{t}T_{b}$ (rotation $R$, $\\det R = +1$, and translation $t$) that best maps the nominal SMR positions in the
robot base frame onto the measured ones: $\\min \\sum_k |R\\,a_k + t - b_k|^2$ (Kabsch; Horn; Arun et al.).""",
"identifiable_mask": """Some parameters cannot be told apart from position measurements (`theta1` and a base
rotation, `d2` and `d3`…). Choose a minimal identifiable set: scale the columns of the stacked Jacobian to unit norm,
take its numerical rank $r$ (singular values above `rtol`·$s_\\max$), and keep the first $r$ pivots of a QR
factorisation with column pivoting. Return a boolean mask.""",
"calibration_alarms": """A calibration report raises alarms a reader must not miss. Implement the four rules of the
exercise on the RMS $\\sqrt{\\overline{\\Delta e^2}}$ of the errors (strict inequalities): `worse` (after > before),
`above_floor` (after > 2 × floor), `overfit` (after > 1.5 × identification), `outliers` (max after > 4 × RMS after).""",
}

EXTRA = {
"jacobian_columns": [code("""
# Try it on the RS10N (not needed for the check): frames and SMR positions at 3 random poses.
from kincal.model.kinematics import identification_jacobian, joint_frames, smr_positions
from kincal.formats.robots import rs10n

robot = rs10n()
rng = np.random.default_rng(seed)
q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(3, 6))
frames, p = joint_frames(robot, q), smr_positions(robot, q)
frames.shape, p.shape  # (3, 7, 4, 4), (3, 3)
""", tags=("open",))],
"ess_from_log_weights": [],
"null_direction": [code("""
# Name the direction (not needed for the check): the RS10N's Jacobian at 20 random poses.
from kincal.analysis.identifiability import format_combination
from kincal.model.kinematics import identification_jacobian
from kincal.formats.robots import rs10n

robot = rs10n()
rng = np.random.default_rng(seed)
q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(20, 6))
x = null_direction(identification_jacobian(robot, q))
print(format_combination(x / x[np.argmax(np.abs(x))], robot.parameter_names, threshold=1e-6))
""", tags=("open",))],
"corrected_target": [code("""
# Try it (not needed for the check): how far do the corrected targets move, and does the first-order
# "mirror" 2 target − p_calibrated(q_nominal) do as well?
from kincal.arm.compensation import tool_frames
from kincal.formats.robots import load_robot

robot = load_robot("rs10n")
rng = np.random.default_rng(seed)
deviations = np.where(np.array(robot.parameter_units) == "rad", rng.normal(0, 1e-3, 24), rng.normal(0, 0.5, 24))
q_nominal = rng.uniform(0.7 * robot.joint_limits[:, 0], 0.7 * robot.joint_limits[:, 1], size=(5, 6))
target = tool_frames(robot, q_nominal)[0][:, :3, 3]
q_calibrated, corrected = corrected_target("rs10n", deviations, target, q_nominal)
mirror = 2 * target - tool_frames(robot.with_deviations(deviations), q_nominal)[0][:, :3, 3]
print("correction [mm]:", np.linalg.norm(corrected - target, axis=1).round(3))
print("mirror off by [µm]:", (1e3 * np.linalg.norm(mirror - corrected, axis=1)).round(2))
""", tags=("open",))],
"calibration_alarms": [code("""
# Open part (not run by `kincal exercises check`): the shipped UR5 tracker campaign, with your register_base and
# calibration_alarms. Run from the exercises/ folder of the repository.
from kincal.arm.workflow import calibrate_arm
from kincal.formats.dataset import read_dataset
from kincal.model.kinematics import smr_positions
from kincal.formats.robots import load_robot

robot = load_robot("../data/examples/ur5.toml")
ident = read_dataset("../data/examples/ur5-tracker/identification.csv", robot, n_parameters=33)
valid = read_dataset("../data/examples/ur5-tracker/validation.csv", robot, n_parameters=0)
T = register_base(smr_positions(robot, ident.joints), ident.positions)  # the nominal arm, registered
before = np.linalg.norm(smr_positions(robot, valid.joints) @ T[:3, :3].T + T[:3, 3] - valid.positions, axis=1)
arm = calibrate_arm(robot, ident, method="lm", validation=valid, identify=("dh", "smr", "base"))
after = np.linalg.norm(smr_positions(arm.calibrated, valid.joints) - valid.positions, axis=1)
in_ident = np.linalg.norm(smr_positions(arm.calibrated, ident.joints) - ident.positions, axis=1)
print(f"validation RMS: registered nominal {np.sqrt(np.mean(before**2)):.3f} mm, calibrated {np.sqrt(np.mean(after**2)):.4f} mm")
calibration_alarms(before, after, in_ident, arm.noise_floor["rms_vs_measured_mm"])
""", tags=("open",))],
}

OPEN4 = [md("""
## Open part — re-run the experiment with another noise model

The memoir assumes Gaussian tracker noise, σ = 0.01 mm per axis (R = 1e-4·I3 mm²), and claims the particle
filter copes better than the EKF with "non-Gaussian noise". Test the claim.

1. Re-run the chapter 4 experiment with heavier-tailed noise, for instance Student-t with ν = 3 or a few outliers,
   from a terminal at the repository root:

   ```
   kincal run-notebook 04_rs10n_experiments -p noise student-t:0.01:3 -p seed 1 --out runs/ex4-student-t
   kincal run-notebook 04_rs10n_experiments -p noise outliers:0.01:0.05:1.0 -p seed 1 --out runs/ex4-outliers
   ```

   (the noise specs are those of `kincal.simulation.parse_noise`), or run the cell below, which does a smaller
   version of the same thing here, with your `delta_e_statistics`.
2. Compare Δe after calibration against the **true** and against the **measured** validation positions, for
   the Gaussian and the heavy-tailed runs, and for at least two seeds.
3. Explain what you see in a few sentences: which statistic moves (mean, RMS, max)? Does the EKF's estimate get
   worse, or only the measured Δe? Is the difference between methods larger than the difference between seeds?
   Use your `noise_floor_ratio` to say how far each run is from the best achievable.
"""),
code("""
# Open part (not run by `kincal exercises check`): a small campaign with another noise model.
from kincal.calibration import calibrate
from kincal.model.error_model import CalibrationModel
from kincal.simulation import simulate_campaign

identification, validation = simulate_campaign("rs10n", noise=noise, n_identification=100, n_validation=100, rng=seed)
result = calibrate("rs10n", identification, method, rng=seed)
after = CalibrationModel("rs10n", validation.joints).positions(result.estimate)
print("against the true positions:    ", delta_e_statistics(after, validation.true_positions))
print("against the measured positions:", delta_e_statistics(after, validation.positions))
""", tags=("open",)),
md("""
*Your explanation here.*
""")]

#: The book's exercise pages (of the repository checkout): their "How it is checked" sentences are the notebooks'.
BOOK_PAGES = Path(__file__).resolve().parents[3] / "book" / "exercises"


def checked_statements(pages: Path = BOOK_PAGES) -> dict[str, str]:
    """``{exercise function: its "How it is checked" sentence}``, read from the ``{exercise}`` blocks of the book."""
    functions = {e.label: name for name, e in EXERCISES.items()}
    out = {}
    for page in sorted(Path(pages).glob("*.md")):
        for block in re.findall(r"^:::\{exercise\}.*?^:::$", page.read_text(encoding="utf-8"), flags=re.S | re.M):
            label = re.search(r"^:label: (\S+)$", block, flags=re.M).group(1)
            out[functions[label]] = re.search(r"^\*\*How it is checked:\*\* (.+)$", block, flags=re.M).group(1)
    return out


#: What `kincal exercises grade` adds to every statement (the teachers' page explains it).
GRADED = ("`kincal exercises grade` checks each exercise at three seeds, runs only the notebook's imports, "
          "`def`/`class` statements and constants (literals, and values computed from them with numpy, math or "
          "scipy), in a process of its own that cannot import `kincal.exercises` nor start `multiprocessing` "
          "processes, and that may write files of at most 1 MiB.")


def build(out: Path) -> list[Path]:
    """Write the student notebook of every chapter into the folder ``out``; the paths written."""
    checked = checked_statements()
    written = []
    for chapter, nb_name in NOTEBOOKS.items():
        title, page = TITLES[chapter]
        exs = exercises_for(chapter)
        module = exs[0].checker.__module__
        checkers = ", ".join(e.checker_name for e in exs)
        params = "seed = 0  # seed of the checkers' random test inputs (any integer)\n"
        if chapter == 4:
            params += 'noise = "student-t:0.01:3"  # open part: noise model of the re-run (kincal.simulation.parse_noise)\nmethod = "ekf"  # open part: calibration method\n'
        cells = [code(params, tags=("parameters",)),
                 code(("import math\n" if chapter == 6 else "") + f"import numpy as np\n\nfrom {module} import {checkers}\n"),
                 md(f"""
    # {title}

    Fill in each function below — keep its name, it is the contract — run its cell, then run the check cell under it.
    A check calls your function on seeded test inputs, compares with a reference and tells you what it expected,
    what came back and where they differ. The statements, hints and solutions are in the book, page
    *Course exercises → {title}* (`book/exercises/{page}.md`).

    From a terminal you can check the whole notebook at once (save it first):
    `kincal exercises check exercises/{nb_name}` (or `python -m kincal.exercises check exercises/{nb_name}`).

    {GRADED}
    """)]
        for k, e in enumerate(exs, start=1):
            cells.append(md(f"## Exercise {chapter}.{k} — {e.title}\n\n{PROSE[e.function]}\n\n"
                            f"**How it is checked:** {checked[e.function]}\n\n(Book: exercise `{e.label}`.)"))
            cells.append(code(stub(e.function), tags=("exercise",)))
            cells.append(code(f"{e.checker_name}({e.function}, seed=seed)", tags=("check",)))
            cells.extend(EXTRA.get(e.function, []))
        if chapter == 4:
            cells.extend(OPEN4)
        for k, cell in enumerate(cells):
            cell["id"] = f"{chapter}-{k:02d}"
        nb = {"cells": cells, "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
                                           "language_info": {"name": "python"}},
              "nbformat": 4, "nbformat_minor": 5}
        path = out / nb_name
        path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for written_path in build(Path(sys.argv[1] if len(sys.argv) > 1 else "exercises")):
        print("wrote", written_path)
