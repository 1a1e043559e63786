"""Exit codes and messages of the command line (issue 12; issue 15 items 13, 15-17).

Bad input is exit 2 with one line; an internal error is exit 1 with one line naming its type
(``--debug`` shows the traceback); a closed pipe ends quietly.
"""

import subprocess
import sys

import pytest

from _helpers_rerun import assert_clean_error, kincal, listing

from kincal.cli import main


def _crash(args):
    raise RuntimeError("an internal fault")


def test_an_internal_error_is_exit_1_in_one_line(monkeypatch, capsys):
    import kincal.cli.fk as fk

    monkeypatch.setattr(fk, "run", _crash)
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: RuntimeError: an internal fault" in err and "--debug" in err
    with pytest.raises(RuntimeError, match="an internal fault"):
        main(["--debug", "fk", "rs10n", "--joints", "0,0,0,0,0,0"])


def test_a_library_value_error_is_not_reported_as_bad_input(monkeypatch, capsys):
    import kincal.cli.fk as fk

    def bug(args):
        raise ValueError("operands could not be broadcast")  # numpy-style, from inside the library

    monkeypatch.setattr(fk, "run", bug)
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0"]) == 1
    assert "internal error: ValueError" in capsys.readouterr().err


def test_input_error_types_are_exit_2(monkeypatch, capsys):
    import kincal.cli.fk as fk
    from kincal.model.dataset import DatasetError
    from kincal.errors import InputError, MissingFileError
    from kincal.model.robot import RobotError

    for error in (InputError("bad parameter x"), DatasetError("file.csv, row 3: bad"), RobotError("arm.toml: bad"),
                  MissingFileError("no such file: a.csv")):
        monkeypatch.setattr(fk, "run", lambda args, error=error: (_ for _ in ()).throw(error))
        assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0"]) == 2
        assert f"error: {error}" in capsys.readouterr().err


def test_every_bad_input_error_type_is_an_input_error():
    """The CLI catches InputError once: each library error type meaning "bad input" must subclass it."""
    from kincal.arm.compensation import CompensationError
    from kincal.model.dataset import DatasetError
    from kincal.errors import InputError, MissingFileError
    from kincal.formats.importing import ImportFileError
    from kincal.pipeline.plan import PipelineInputError
    from kincal.arm.planning import PlanError
    from kincal.analysis.registration import RegistrationError
    from kincal.model.robot import RobotError
    from kincal.simulation.noise import NoiseSpecError
    from kincal.study.engine import StudyCacheError
    from kincal.formats.targets import TargetsError
    from kincal.formats.urdf import URDFError

    for error in (CompensationError, DatasetError, ImportFileError, MissingFileError, NoiseSpecError, PipelineInputError,
                  PlanError, RegistrationError, RobotError, StudyCacheError, TargetsError, URDFError):
        assert issubclass(error, InputError), error
    assert issubclass(MissingFileError, FileNotFoundError)
    import kincal.errors

    assert not hasattr(kincal.errors, "input_error_types")


def test_a_file_not_found_inside_the_library_is_an_internal_error(monkeypatch, capsys):
    import kincal.cli.fk as fk

    monkeypatch.setattr(fk, "run", lambda args: (_ for _ in ()).throw(FileNotFoundError("package data missing")))
    assert main(["fk", "rs10n", "--joints", "0,0,0,0,0,0"]) == 1
    assert "internal error: FileNotFoundError" in capsys.readouterr().err


def test_a_closed_pipe_ends_quietly_in_process(monkeypatch, capsys):
    class ClosedPipe:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["exercises", "list"]) == 0
    assert capsys.readouterr().err == ""


def test_a_closed_pipe_ends_quietly():
    proc = subprocess.run(f"{sys.executable} -m kincal exercises list | head -c 10", shell=True,
                          capture_output=True, text=True)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("args, words", [
    (["simulate", "rs10n", "--seed", "-1", "--out", "o"], ["--seed"]),
    (["simulate", "rs10n", "--seed", "1", "--n-identification", str(10**12), "--out", "o"],
     ["--n-identification", "limit of 100,000"]),
    (["simulate", "rs10n", "--seed", "1", "--out", "f/sub"], ["cannot write the output folder", "f"]),
    (["study", "--cache", "f", "--out", "o"], ["--cache f is a file"]),
    (["study", "--cache", "c", "--out", "o", "--progress-every", "0"], ["--progress-every"]),
])
def test_options_are_named(tmp_path, args, words):
    (tmp_path / "f").write_text("a file")
    assert_clean_error(kincal(*args, cwd=tmp_path), 2, *words)
    assert listing(tmp_path) == ["f"]


def test_a_study_cache_record_that_is_not_an_object_is_named(tmp_path):
    """A JSON list where a record should be: exit 2, the file named (the study cannot run until found)."""
    from kincal.study.design import design
    from kincal.study.engine import TrialCache

    specs = [spec for sub in design("ci").values() for spec in sub]
    path = TrialCache(tmp_path / "cache").path(specs[0])
    path.write_text("[1, 2]")
    proc = kincal("study", "--cache", "cache", "--out", "o", cwd=tmp_path)
    assert_clean_error(proc, 2, path.name, "not an object")
    assert not (tmp_path / "o").exists()
