"""The robustness totals table of issue 23: run the second round's case classes against a checkout.

Each case is a command a user could type, with what a clean answer is: ``ok`` (exit 0),
``error`` (exit 2, one message naming every culprit, no traceback, no partial output),
``alarm`` (exit 3 under ``--strict``: a wrong result flagged) or ``code N``. A case's
outcome is put in exactly one class, worst first:

hang              the command did not finish within the time limit
input modified    an input (or a user file next to the output) changed or vanished
traceback         a Python traceback, or exit 1 for a bad input ("a bug in kincal")
silent acceptance exit 0 where an error or an alarm was due
absent            a valid input refused, or a wanted exit code not given
partial output    the command failed and left its output behind
unclear           the right exit code, but the message misses a culprit
nondeterminism    the same command twice gave different output files
clean             everything as it should be

Usage (from a checkout; ``--src`` picks the ``src`` folder of another checkout, e.g. the
main of before a change, to print the "before" column)::

    .venv/bin/python tools/robustness_table.py [--src OTHER/src] [--markdown] [--only NAME]

The cases are classes of issue 23's report, written anew; the suite's own tests of each class
live in ``tests/robustness/``. This script is a measurement, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
CLASSES = ["clean", "traceback", "silent acceptance", "unclear", "absent", "partial output",
           "input modified", "hang", "nondeterminism"]


@dataclass
class Case:
    """One command and what a clean answer to it is."""

    name: str
    argv: list[str]
    expect: str  # "ok", "error", "alarm" or "code N"
    culprits: tuple[str, ...] = ()
    setup: Callable[[Path], None] | None = None
    keep: tuple[str, ...] = ()  # paths (relative to the case folder) that must survive unchanged
    output: str | None = None  # the output path, which must not exist after a failure
    repeat: bool = False  # run twice and compare the output files
    signal_after: float | None = None  # send SIGTERM after this many seconds
    timeout: float = 120.0
    then: list[str] | None = None  # a command that must then succeed on the output (e.g. read it back)
    long_running: bool = False  # a time-out means the command started computing instead of refusing
    tags: list[str] = field(default_factory=list)


def _write(path: Path, text: str | bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)


HEADER = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\n"


def _csv_with(rows: list[str]) -> Callable[[Path], None]:
    def setup(tmp: Path) -> None:
        _write(tmp / "bad.csv", HEADER + "".join(r + "\n" for r in rows))
    return setup


def _good_rows(tmp: Path, n: int = 30) -> list[str]:
    lines = (tmp / "camp" / "identification.csv").read_text().splitlines()
    cols = lines[0].split(",")
    keep = [cols.index(c) for c in HEADER.strip().split(",")]
    return [",".join(line.split(",")[i] for i in keep) for line in lines[1:n + 1]]


def _ident_with_cell(cell: str) -> Callable[[Path], None]:
    def setup(tmp: Path) -> None:
        rows = _good_rows(tmp)
        first = rows[0].split(",")
        first[1] = cell
        rows[0] = ",".join(first)
        _write(tmp / "bad.csv", HEADER + "".join(r + "\n" for r in rows))
    return setup


def _mkfifo(name: str) -> Callable[[Path], None]:
    def setup(tmp: Path) -> None:
        os.mkfifo(tmp / name)
    return setup


def _shuffled_validation(tmp: Path) -> None:
    """The validation file with its measured positions given to other rows."""
    import numpy as np
    lines = (tmp / "camp" / "validation.csv").read_text().splitlines()
    body = [line.split(",") for line in lines[1:]]
    order = np.random.default_rng(0).permutation(len(body))
    shuffled = [row[:6] + body[j][6:9] + row[9:] for row, j in zip(body, order)]
    _write(tmp / "shuffled.csv", lines[0] + "\n" + "\n".join(",".join(r) for r in shuffled) + "\n")


def _scaled(source: str, target: str, factor: float) -> Callable[[Path], None]:
    def setup(tmp: Path) -> None:
        lines = (tmp / "camp" / source).read_text().splitlines()
        out = [lines[0]]
        for line in lines[1:]:
            cells = line.split(",")
            cells[6:9] = [repr(float(c) * factor) for c in cells[6:9]]
            out.append(",".join(cells))
        _write(tmp / target, "\n".join(out) + "\n")
    return setup


def _thesis(tmp: Path) -> None:
    _write(tmp / "mywork" / "thesis" / "ch1.tex", "x\n")


def _shadow_folder(tmp: Path) -> None:
    (tmp / "ur5").mkdir()


def _robot_with_cr(tmp: Path) -> None:
    text = (REPO / "data" / "examples" / "ur5.toml").read_text()
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("name"):
            lines[i] = 'name = "ur5\\rcopy"'
            break
    _write(tmp / "cr.toml", "\n".join(lines) + "\n")


def _urdf_rpy(tmp: Path) -> None:
    _write(tmp / "arm.urdf", """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 1.5708 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
""")


def _nested_json(tmp: Path) -> None:
    _write(tmp / "nested.txt", "[" * 100000 + "]" * 100000)


CAMP = "camp/identification.csv"
VALID = "camp/validation.csv"


def cases(src: Path = REPO / "src") -> list[Case]:
    """The case classes of the second robustness round (issue 23), one or more commands each.

    ``src`` is the ``src`` folder of the kincal under test: the cache case points inside it.
    """
    cal = ["calibrate", "rs10n", CAMP, "--no-figures"]
    return [
        # data loss
        Case("force-user-folder", ["simulate", "rs10n", "--seed", "1", "--n-identification", "10",
                                   "--n-validation", "10", "--out", "mywork", "--force"],
             "error", ("mywork",), setup=_thesis, keep=("mywork/thesis/ch1.tex",)),
        Case("export-onto-fifo", ["export", "rs10n", "--format", "toml", "--out", "pipe", "--force"],
             "error", ("pipe",), setup=_mkfifo("pipe"), timeout=20),
        # special files, sizes, depth
        Case("fifo-measurements", ["calibrate", "rs10n", "fifo.csv", "--out", "o"], "error", ("fifo.csv",),
             setup=_mkfifo("fifo.csv"), output="o", timeout=30),
        Case("dev-zero-measurements", ["calibrate", "rs10n", "/dev/zero", "--out", "o"], "error",
             ("/dev/zero",), output="o", timeout=60),
        Case("cr-only-csv", ["calibrate", "rs10n", "cr.csv", "--out", "o"], "error", ("cr.csv",),
             setup=lambda t: _write(t / "cr.csv", b"\r\r\r"), output="o"),
        Case("whitespace-csv", ["calibrate", "rs10n", "ws.csv", "--out", "o"], "error", ("ws.csv",),
             setup=lambda t: _write(t / "ws.csv", "   \n \t \n"), output="o"),
        Case("huge-cell", ["calibrate", "rs10n", "bad.csv", "--out", "o"], "error", ("bad.csv",),
             setup=_ident_with_cell("1" * 200_000), output="o"),
        Case("underscore-number", ["calibrate", "rs10n", "bad.csv", "--out", "o"], "error",
             ("bad.csv", "row"), setup=_ident_with_cell("17_97.06"), output="o"),
        Case("arabic-indic-digits", ["calibrate", "rs10n", "bad.csv", "--out", "o"], "error",
             ("bad.csv", "row"), setup=_ident_with_cell("\u0661\u0662"), output="o"),
        Case("nested-option", [*cal, "-o", "measurement_std=" + "[" * 5000 + "]" * 5000, "--out", "o"],
             "error", ("measurement_std",), output="o"),
        # options named, validated
        Case("n-particles-zero", [*cal, "--method", "pf-memoir", "-o", "n_particles=0", "--out", "o"],
             "error", ("n_particles",), output="o"),
        Case("n-particles-fraction", [*cal, "--method", "pf-memoir", "-o", "n_particles=2.5", "--out", "o"],
             "error", ("n_particles",), output="o"),
        Case("n-particles-huge", [*cal, "--method", "pf-memoir", "-o", "n_particles=1000000000", "--out", "o"],
             "error", ("n_particles",), output="o"),
        Case("std-huge", [*cal, "-o", "measurement_std=1e300", "--out", "o"], "error",
             ("measurement_std",), output="o"),
        Case("std-tiny", [*cal, "-o", "measurement_std=1e-300", "--out", "o"], "error",
             ("measurement_std",), output="o"),
        Case("std-bool", [*cal, "-o", "measurement_std=true", "--out", "o"], "error",
             ("measurement_std",), output="o"),
        Case("std-and-covariance", [*cal, "-o", "measurement_std=0.01", "-o",
                                    "measurement_covariance=[0.0001,0.0001,0.0001]", "--out", "o"],
             "error", ("measurement_std", "measurement_covariance"), output="o"),
        Case("repeated-option", [*cal, "-o", "measurement_std=0.01", "-o", "measurement_std=0.02",
                                 "--out", "o"], "error", ("measurement_std",), output="o"),
        Case("xtol-negative", [*cal, "-o", "xtol=-1", "--out", "o"], "error", ("xtol",), output="o"),
        Case("method-empty", [*cal, "--method", "", "--out", "o"], "error", ("method",), output="o"),
        Case("ekfpf-unknown-option", [*cal, "--method", "ekf+pf", "-o", "bogus=1", "--out", "o"],
             "error", ("bogus", "ekf+pf"), output="o"),
        Case("tracker-nan", ["simulate", "rs10n", "--seed", "1", "--tracker", "nan,0,0", "--out", "o"],
             "error", ("tracker",), output="o"),
        Case("n-identification-zero", ["simulate", "rs10n", "--seed", "1", "--n-identification", "0",
                                       "--out", "o"], "error", ("n-identification",), output="o"),
        Case("memoir-truth-other-arm", ["simulate", "ur5", "--seed", "1", "--out", "o"], "error",
             ("realistic",), output="o"),
        Case("coverage-full", ["simulate", "rs10n", "--seed", "1", "--coverage", "full",
                               "--n-identification", "10", "--n-validation", "10", "--out", "o"], "ok"),
        Case("negative-comma-list", ["fk", "rs10n", "--joints", "-0.2,-0.5,0.3,0,0.1,0"], "ok"),
        Case("negative-tracker", ["plan", "rs10n", "--n", "10", "--tracker", "-3300,0,0", "--seed", "1",
                                  "--out", "plan"], "ok"),
        Case("builtin-shadowed", ["fk", "ur5", "--joints", "0,0,0,0,0,0"], "ok", setup=_shadow_folder),
        Case("grade-time-inf", ["exercises", "grade", "subs", "--out", "g.csv", "--time-limit", "inf"],
             "error", ("time-limit",), setup=_submissions, output="g.csv", long_running=True, timeout=60),
        Case("grade-memory-tiny", ["exercises", "grade", "subs", "--out", "g.csv", "--memory-limit", "10MiB"],
             "error", ("memory-limit",), setup=_submissions, output="g.csv", long_running=True, timeout=60),
        # policy
        Case("cache-in-sources", ["study", "--size", "ci", "--cache", str(src / "kincal" / "x"),
                                  "--out", "s"], "error", ("cache",), output="s", long_running=True, timeout=30),
        Case("cache-cwd", ["study", "--size", "ci", "--cache", ".", "--out", "s"], "error", ("cache",),
             output="s", long_running=True, timeout=30),
        Case("urdf-rpy-rounded", ["fk", "arm.urdf", "--joints", "0,0,0"], "ok", setup=_urdf_rpy),
        # wrong results flagged
        Case("validation-shuffled", [*cal, "--validate", "shuffled.csv", "--strict", "--out", "o"], "alarm",
             setup=_shuffled_validation),
        Case("validation-scaled", [*cal, "--validate", "scaled.csv", "--strict", "--out", "o"], "alarm",
             setup=_scaled("validation.csv", "scaled.csv", 1.01)),
        Case("identification-scaled", ["calibrate", "rs10n", "scaled.csv", "--validate", VALID, "--strict",
                                       "--no-figures", "--out", "o"], "alarm",
             setup=_scaled("identification.csv", "scaled.csv", 1.01)),
        Case("iekf-good", ["calibrate", "rs10n", CAMP, "--validate", VALID, "--method", "iekf", "--strict",
                           "--no-figures", "--out", "o"], "ok"),
        # robot files read back: a name the writer could not write back is refused when read, by name
        Case("robot-name-cr", ["calibrate", "cr.toml", "camp/ur5-ident.csv", "--no-figures", "--out", "o"],
             "error", ("cr.toml", "name"), setup=lambda t: (_robot_with_cr(t), _ur5_campaign(t)), output="o"),
        Case("robot-written-reads-back", ["calibrate", "ur5", "camp/ur5-ident.csv", "--no-figures", "--out", "o"],
             "ok", setup=_ur5_campaign, then=["fk", "o/robot.toml", "--joints", "0,0,0,0,0,0"]),
        # signals, repeatability
        Case("sigterm-calibrate", [*cal, "--method", "pf-memoir", "-o", "n_particles=20000", "--out", "o"],
             "code 143", signal_after=4.0, output="o"),
        Case("same-seed-same-files", ["simulate", "rs10n", "--seed", "3", "--n-identification", "10",
                                      "--n-validation", "10", "--out", "rep"], "ok", repeat=True),
    ]


def _submissions(tmp: Path) -> None:
    """One student notebook (the blank chapter 1 exercises) in ``subs``."""
    notebook = sorted((REPO / "exercises").glob("*.ipynb"))[0]
    _write(tmp / "subs" / "alice.ipynb", notebook.read_bytes())


def _ur5_campaign(tmp: Path) -> None:
    src = REPO / "data" / "examples" / "ur5-tracker" / "identification.csv"
    _write(tmp / "camp" / "ur5-ident.csv", src.read_bytes())


def _hashes(root: Path) -> dict[str, str]:
    out = {}
    for path in sorted(root.rglob("*")):
        st = path.lstat()
        if stat.S_ISREG(st.st_mode):
            out[str(path.relative_to(root))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _run(case: Case, cwd: Path, env: dict) -> tuple[int | None, str]:
    proc = subprocess.Popen([sys.executable, "-m", "kincal", *case.argv], cwd=cwd, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        if case.signal_after is not None:
            try:
                out, err = proc.communicate(timeout=case.signal_after)
                return proc.returncode, out + err
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=case.timeout)
        return proc.returncode, out + err
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None, ""


def classify(case: Case, base: Path, env: dict) -> tuple[str, str]:
    """Run ``case`` in a fresh folder copied from ``base``; return (class, one-line detail)."""
    with tempfile.TemporaryDirectory(prefix=f"rb-{case.name}-") as tmp_name:
        tmp = Path(tmp_name)
        subprocess.run(["cp", "-a", f"{base}/.", str(tmp)], check=True)
        if case.setup:
            case.setup(tmp)
        before = _hashes(tmp)
        code, text = _run(case, tmp, env)
        after = _hashes(tmp)
        last = next((ln for ln in reversed(text.strip().splitlines()) if ln.strip()), "")[:160]
        if code is None:
            if case.long_running:
                return "silent acceptance", f"started computing (still running after {case.timeout:.0f} s)"
            return "hang", f"no answer in {case.timeout:.0f} s"
        changed = [p for p, h in before.items() if after.get(p) != h and not p.startswith(("o/", "plan/"))]
        lost = [k for k in case.keep if not (tmp / k).exists()]
        if changed or lost:
            return "input modified", f"exit {code}; changed/lost: {(changed + lost)[:3]}"
        if "Traceback" in text or (code == 1 and case.expect in ("error", "ok")):
            return "traceback", f"exit {code}: {last}"
        wanted = {"ok": 0, "error": 2, "alarm": 3}.get(case.expect)
        if wanted is None:
            wanted = int(case.expect.split()[1])
        if code != wanted:
            if code == 0:
                return "silent acceptance", f"exit 0, wanted {wanted}: {last}"
            return "absent", f"exit {code}, wanted {wanted}: {last}"
        if code != 0 and case.output and (tmp / case.output).exists():
            return "partial output", f"exit {code} left {case.output}"
        missing = [c for c in case.culprits if c.lower() not in text.lower()]
        if missing:
            return "unclear", f"message misses {missing}: {last}"
        if case.then:
            code_then, text_then = _run(Case(case.name, case.then, "ok"), tmp, env)
            if code_then != 0:
                last_then = (text_then.strip().splitlines() or [""])[-1][:160]
                return "silent acceptance", f"exit 0, but its output does not read back: {last_then}"
        if case.repeat:
            first = _hashes(tmp / case.argv[case.argv.index("--out") + 1])
            subprocess.run(["rm", "-rf", str(tmp / "rep")], check=True)
            _run(case, tmp, env)
            second = _hashes(tmp / "rep")
            volatile = {p for p in first if p.endswith((".json",))}
            if {p: h for p, h in first.items() if p not in volatile} != \
                    {p: h for p, h in second.items() if p not in volatile}:
                return "nondeterminism", "two runs with one seed differ"
        return "clean", f"exit {code}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--src", type=Path, default=REPO / "src", help="the src folder of the kincal to test")
    parser.add_argument("--markdown", action="store_true", help="print the totals as a Markdown table")
    parser.add_argument("--only", action="append", default=[], help="run only the named case(s)")
    args = parser.parse_args(argv)
    env = {k: v for k, v in os.environ.items() if not k.startswith("KINCAL_")}
    env["PYTHONPATH"] = str(args.src.resolve())
    chosen = [c for c in cases(args.src.resolve()) if not args.only or c.name in args.only]
    totals = dict.fromkeys(CLASSES, 0)
    with tempfile.TemporaryDirectory(prefix="rb-base-") as base_name:
        base = Path(base_name)
        subprocess.run([sys.executable, "-m", "kincal", "simulate", "rs10n", "--seed", "1", "--truth", "realistic",
                        "--n-identification", "40", "--n-validation", "40", "--out", "camp"],
                       cwd=base, env=env, check=True, capture_output=True)
        for case in chosen:
            t0 = time.monotonic()
            verdict, detail = classify(case, base, env)
            totals[verdict] += 1
            print(f"{case.name:28s} {verdict:18s} {time.monotonic() - t0:5.1f} s  {detail}", flush=True)
    print()
    if args.markdown:
        print("| cases | " + " | ".join(CLASSES) + " |")
        print("|---" * (len(CLASSES) + 1) + "|")
        print(f"| {len(chosen)} | " + " | ".join(str(totals[c]) for c in CLASSES) + " |")
    else:
        print(f"{len(chosen)} cases: " + ", ".join(f"{totals[c]} {c}" for c in CLASSES))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
