"""Library messages go through :mod:`logging`: silent by default, shown by the ``kincal`` command."""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest

from kincal.cli import main
from kincal.io.output import recover_folder, write_marker

SIMULATE = ["simulate", "rs10n", "--n-identification", "6", "--n-validation", "3", "--seed", "1"]


def _dead_pid() -> int:
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    return int(proc.stdout)


def _left_by_a_killed_replacement(out):
    """The state a SIGKILL between the two renames of a replacement leaves: the previous result in .OUT.old.*."""
    old = out.parent / f".{out.name}.old.x"
    (old / out.name).mkdir(parents=True)
    (old / out.name / "result.txt").write_text("old")
    write_marker(old / out.name)
    (old / ".kincal-pid").write_text(f"{_dead_pid()}\n")
    return old


def _left_by_a_killed_run(out):
    partial = out.parent / f".{out.name}.partial.x"
    partial.mkdir()
    (partial / ".kincal-pid").write_text(f"{_dead_pid()}\n")
    return partial


def test_the_library_installs_no_handler_but_a_null_one():
    handlers = logging.getLogger("kincal").handlers
    assert handlers and all(isinstance(h, logging.NullHandler) for h in handlers)


def test_the_library_is_silent_by_default(tmp_path, capfd):
    out = tmp_path / "out"
    _left_by_a_killed_replacement(out)
    assert recover_folder(out) == out
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


def test_the_library_logs_the_recovery(tmp_path, caplog):
    out = tmp_path / "out"
    _left_by_a_killed_replacement(out)
    with caplog.at_level(logging.WARNING, logger="kincal"):
        recover_folder(out)
    assert [r.levelname for r in caplog.records] == ["WARNING"]
    assert "restored the previous" in caplog.records[0].getMessage()


@pytest.mark.parametrize("quiet", [[], ["-q"]])
def test_the_command_shows_warnings_even_when_quiet(tmp_path, capsys, quiet):
    out = tmp_path / "camp"
    _left_by_a_killed_replacement(out)
    assert main(quiet + SIMULATE + ["--out", str(out), "--force"]) == 0
    err = capsys.readouterr().err
    assert f"kincal simulate: warning: restored the previous {out}" in err
    assert logging.getLogger("kincal").handlers == [h for h in logging.getLogger("kincal").handlers
                                                    if isinstance(h, logging.NullHandler)]  # removed after the run


def test_the_command_shows_info_unless_quiet_and_debug_with_verbose(tmp_path, capsys):
    out = tmp_path / "camp"
    partial = _left_by_a_killed_run(out)
    assert main(SIMULATE + ["--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"kincal simulate: removed {partial}, the unfinished output of process" in err
    assert "debug" not in err.lower()

    _left_by_a_killed_run(out)
    assert main(["-q"] + SIMULATE + ["--out", str(out), "--force"]) == 0
    assert "removed" not in capsys.readouterr().err

    _left_by_a_killed_replacement(out)  # out exists: the stale copy is only deleted (a debug line)
    assert main(["-v"] + SIMULATE + ["--out", str(out), "--force"]) == 0
    assert f"kincal simulate: removed {out.parent / '.camp.old.x'}, left by process" in capsys.readouterr().err


def test_quiet_is_one_global_option_written_before_or_after_the_command():
    from kincal.cli import build_parser
    from kincal.cli.arguments import join_negative_values

    parser = build_parser()
    for argv in (["-q", "reproduce"], ["reproduce", "-q"], ["reproduce", "--quiet"]):
        assert parser.parse_args(join_negative_values(argv)).quiet
    assert not parser.parse_args(["reproduce"]).quiet
    assert parser.parse_args(join_negative_values(["fk", "rs10n", "--joints", "0,0,0,0,0,0", "-v"])).verbose == 1


def test_smc_progress_is_silent_by_default_and_reported_inside_report_progress(capfd):
    import io

    import numpy as np

    from kincal.particles.cloud import Gaussian
    from kincal.particles.smc import smc_sampler
    from kincal.progress import report_progress, tqdm_progress

    def log_likelihood(x):
        return -0.5 * np.sum((x - 1.0) ** 2, axis=1) / 0.1**2

    reference = Gaussian(np.zeros(2), np.eye(2))
    quiet = smc_sampler(log_likelihood, reference, np.random.default_rng(3), n_particles=200)
    assert capfd.readouterr().err == ""
    steps = []
    with report_progress(lambda task: (lambda step, lam: steps.append((task, step, lam)))):
        seen = smc_sampler(log_likelihood, reference, np.random.default_rng(3), n_particles=200)
    np.testing.assert_array_equal(seen.particles, quiet.particles)  # reporting changes nothing
    assert [s[1] for s in steps] == list(range(1, len(seen.temperatures)))
    assert steps[-1][0] == "smc" and steps[-1][2] == 1.0
    stream = io.StringIO()
    with report_progress(tqdm_progress(file=stream, disable=False)):
        smc_sampler(log_likelihood, reference, np.random.default_rng(3), n_particles=200)
    assert "smc tempering" in stream.getvalue() and "100%" in stream.getvalue()
    with report_progress(tqdm_progress()):  # pytest's stderr is not a terminal: no bar
        smc_sampler(log_likelihood, reference, np.random.default_rng(3), n_particles=200)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("quiet, expected", [([], None), (["-q"], False)])
def test_study_command_draws_its_bar_unless_quiet(tmp_path, monkeypatch, quiet, expected):
    import kincal.study.report as report

    seen = {}

    class Stop(Exception):
        pass

    def fake_run_sized_study(size, **options):
        seen.update(options)
        raise Stop

    monkeypatch.setattr(report, "run_sized_study", fake_run_sized_study)
    with pytest.raises(Stop):
        main(quiet + ["--debug", "study", "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out")])
    assert seen["progress_stream"] is expected  # None: a bar when stderr is a terminal
