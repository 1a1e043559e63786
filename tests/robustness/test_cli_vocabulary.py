"""One command-line vocabulary (issue 24) and the option cases of issue 23.

The same bad value is the same exit code in every command (every bad-input error is an
InputError, caught once); numbers go through one strict parser; comma lists may start with a
minus sign; ROBOT, --seed, --jobs, --angle-unit, -q/-v and the exit codes mean one thing
everywhere; method options are checked for type and range with the option named.
"""

from __future__ import annotations

import argparse
import json
import os
import signal

import numpy as np
import pytest

from kincal.cli import COMMANDS, build_parser, main
from kincal.cli import arguments as A
from kincal.errors import InputError, check_integer


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A folder with a small UR5 campaign (identification.csv) and the UR5 robot file."""
    from kincal.formats.dataset import write_dataset
    from kincal.formats.robots import load_robot
    from kincal.formats.robot_file import write_robot_file
    from kincal.simulation import simulate_campaign

    monkeypatch.chdir(tmp_path)
    ident, _ = simulate_campaign("ur5", truth="realistic", n_identification=30, n_validation=1, rng=4)
    write_dataset(ident, tmp_path / "identification.csv")
    write_robot_file(load_robot("ur5"), tmp_path / "ur5.toml")
    return tmp_path


def _error(capsys, argv, code=2):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == code, err
    assert "Traceback" not in err
    return err


# --- one strict number parser ---------------------------------------------------------------------


@pytest.mark.parametrize("text", ["17_97.06", "١٢", "１２", "0x10", "nan", "-inf", "Infinity", "1e999", "", " ",
                                  "1,5", "1.2.3", "e5", "--1"])
def test_the_number_parser_refuses(text):
    with pytest.raises(InputError, match="--x"):
        A.parse_number(text, "--x")


@pytest.mark.parametrize("text, value", [("-1.5e3", -1500.0), ("+.5", 0.5), ("3.", 3.0), (" 7 ", 7.0), ("0", 0.0)])
def test_the_number_parser_reads(text, value):
    assert A.parse_number(text, "--x") == value


@pytest.mark.parametrize("text", ["1_0", "١", "2.0", "true", "1e3", ""])
def test_the_integer_type_refuses(text):
    with pytest.raises(argparse.ArgumentTypeError, match="whole number"):
        A.integer(0)(text)


@pytest.mark.parametrize("value", [True, 2.5, 1e9, "3", None, -1])
def test_the_one_integer_check(value):
    with pytest.raises(InputError, match="n must be a whole number"):
        check_integer("n", value, 0)
    assert check_integer("n", np.int64(3), 0, 5) == 3


# --- the same bad value is exit 2 in every command -------------------------------------------------


NON_FINITE = [
    (["fk", "rs10n", "--joints", "0,0,nan,0,0,0"], "--joints"),
    (["simulate", "rs10n", "--tracker", "nan,0,0", "--out", "o"], "--tracker"),
    (["simulate", "rs10n", "--tracker", "inf,0,0", "--out", "o"], "--tracker"),
    (["plan", "rs10n", "--n", "20", "--tracker", "nan,0,0", "--out", "o"], "--tracker"),
    (["calibrate", "ur5.toml", "identification.csv", "--smr", "0,nan,0", "--out", "o"], "--smr"),
    (["calibrate", "ur5.toml", "identification.csv", "-o", "measurement_std=NaN", "--out", "o"], "measurement_std"),
    (["compensate", "ur5.toml", "t.csv", "--nominal", "ur5", "--reference", "0,0,0,inf,0,0", "--out", "o"],
     "--reference"),
    (["study", "--base-seed", "nan", "--cache", "c", "--out", "o"], "--base-seed"),
]


@pytest.mark.parametrize("argv, name", NON_FINITE, ids=[f"{a[0]}-{n}" for a, n in NON_FINITE])
def test_a_non_finite_value_is_exit_2_in_every_command(capsys, work, argv, name):
    err = _error(capsys, argv)
    assert name in err
    assert not (work / "o").exists()


def test_a_nan_tracker_given_to_the_library_is_an_input_error():
    from kincal.simulation import simulate_campaign

    with pytest.raises(InputError, match="tracker_position"):
        simulate_campaign("rs10n", n_identification=5, n_validation=1, tracker_position=[np.nan, 0, 0], rng=1)


# --- comma lists with a leading minus sign ----------------------------------------------------------


def test_fk_reads_any_random_joint_configuration(capsys):
    """200 random configurations within the limits: about half start with a minus sign."""
    from kincal import forward_kinematics, rs10n

    robot = rs10n()
    rng = np.random.default_rng(20241222)
    low, high = np.rad2deg(robot.joint_limits[:, 0]), np.rad2deg(robot.joint_limits[:, 1])
    q_deg = rng.uniform(low, high, size=(200, robot.n_joints))
    assert (q_deg[:, 0] < 0).sum() > 50
    for row in q_deg:
        assert main(["fk", "rs10n", "--joints", ",".join(repr(float(v)) for v in row), "--precision", "9"]) == 0
        out = capsys.readouterr().out
        printed = np.array(out.split("base_T_flange [mm]:")[1].split("SMR offset")[0].replace("[", " ")
                           .replace("]", " ").split(), dtype=float).reshape(4, 4)
        expected = forward_kinematics(robot.replace(base=np.eye(4)), np.deg2rad(row))[0]
        np.testing.assert_allclose(printed, expected, rtol=0, atol=1e-8)


def test_negative_lists_after_their_options_in_simulate_and_plan(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "rs10n", "--tracker", "-3300,0,0", "--n-identification", "8", "--n-validation", "2",
                 "--out", "camp"]) == 0
    assert json.loads((tmp_path / "camp" / "campaign.json").read_text())["settings"]["tracker"] == [-3300.0, 0.0, 0.0]
    assert A.join_negative_values(["plan", "rs10n", "--tracker", "-3300,-1,0"])[-1] == "--tracker=-3300,-1,0"


# --- ROBOT, --seed, --jobs, --angle-unit, -q/-v: one meaning -----------------------------------------


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_robot_is_positional_with_one_help_text_in_every_command():
    from kincal.formats.robots import builtin_robot_names

    assert sorted(A.BUILTIN_ROBOTS) == builtin_robot_names()
    with_robot = {"fk", "simulate", "calibrate", "plan", "export", "import"}
    for name, sub in _subparsers().items():
        robot = [a for a in sub._actions if a.dest == "robot"]
        if name in with_robot:
            assert robot and not robot[0].option_strings and A.ROBOT_HELP in robot[0].help, name
        else:
            assert not robot or not robot[0].option_strings, name


def test_seed_jobs_and_angle_unit_mean_the_same_everywhere():
    seen = {"--seed": 0, "--jobs": 0, "--angle-unit": 0}
    for name, sub in _subparsers().items():
        if name == "exercises":  # its subcommands are helper grader's
            continue
        for action in sub._actions:
            flag = next((f for f in action.option_strings if f in seen), None)
            if flag is None:
                continue
            seen[flag] += 1
            if flag == "--seed":
                assert action.default == 0 and action.type("5") == 5, name
                with pytest.raises(argparse.ArgumentTypeError):
                    action.type("-1")
            elif flag == "--jobs":
                assert action.default == 0 and action.type("0") == 0, name
            else:
                assert action.default == "deg" and action.choices == ("deg", "rad"), name
    assert all(seen.values()), seen
    assert A.resolve_jobs(0) == (os.cpu_count() or 1) and A.resolve_jobs(3) == 3


def test_quiet_and_verbose_are_global_only():
    for name, sub in _subparsers().items():
        flags = {f for a in sub._actions for f in a.option_strings}
        assert not flags & {"-q", "--quiet", "-v", "--verbose"}, name
    assert A.join_negative_values(["calibrate", "x", "-q", "-v"])[:2] == ["-q", "-v"]


def test_fk_angle_unit(capsys):
    assert main(["fk", "rs10n", "--joints", "90,0,0,0,0,0"]) == 0
    degrees = capsys.readouterr().out
    assert main(["fk", "rs10n", "--joints", repr(np.pi / 2) + ",0,0,0,0,0", "--angle-unit", "rad"]) == 0
    assert capsys.readouterr().out == degrees


def test_a_builtin_name_wins_over_a_folder_of_that_name(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ur5").mkdir()
    assert main(["fk", "ur5", "--joints", "0,-90,0,0,0,0"]) == 0
    assert "Universal Robots UR5" in capsys.readouterr().out
    assert "robot file 'ur5' is a directory" in _error(capsys, ["fk", "./ur5", "--joints", "0,-90,0,0,0,0"])
    assert A.robot_inputs("ur5", "./ur5", None) == [tmp_path.joinpath("ur5").relative_to(tmp_path)]


def test_import_takes_robot_first(capsys, tmp_path):
    usage = _error(capsys, ["import", "--robot", "ur10", "f.csv", "--out", "o"])
    assert "unrecognized arguments: --robot" in usage or "ROBOT" in usage


# --- exit codes: one list ----------------------------------------------------------------------------


def test_exit_codes_are_one_documented_list(capsys):
    assert set(A.EXIT_CODES) == {0, 1, 2, 3, 4, 130, 143}
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for code in A.EXIT_CODES:
        assert f"\n  {code:<4d} " in text
    for name in COMMANDS:
        if name in ("exercises", "import_"):
            continue
        command = {"reproduce": "reproduce"}.get(name, name)
        assert main([command, "--help"]) == 0
        assert "exit codes:" in capsys.readouterr().out, name
    import kincal.calibration.alarms

    assert not hasattr(kincal.calibration.alarms, "EXIT_ALARM")  # a CLI code lives in the CLI


@pytest.mark.parametrize("command", ["fk", "simulate", "calibrate", "plan", "export", "compensate", "study",
                                     "import_", "reproduce"])
def test_sigterm_is_143_in_every_command(monkeypatch, capsys, command):
    import importlib

    module = importlib.import_module(f"kincal.cli.{command}")
    name = "run_reproduce" if command == "reproduce" else "run"

    def terminated(args):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt")  # pragma: no cover

    monkeypatch.setattr(module, name, terminated)
    argv = {"fk": ["fk", "rs10n", "--joints", "0,0,0,0,0,0"], "simulate": ["simulate", "rs10n", "--out", "o"],
            "calibrate": ["calibrate", "rs10n", "i.csv", "--out", "o"], "plan": ["plan", "rs10n", "--n", "5", "--out", "o"],
            "export": ["export", "rs10n", "--out", "o.urdf"], "compensate": ["compensate", "r", "t.csv", "--nominal", "r",
                                                                            "--out", "o"],
            "study": ["study", "--cache", "c", "--out", "o"], "import_": ["import", "rs10n", "f.csv", "--out", "o"],
            "reproduce": ["reproduce"]}[command]
    assert main(argv) == 143
    assert "terminated (SIGTERM)" in capsys.readouterr().err


# --- issue 23: method options checked for type and range, the option named ------------------------------


CALIBRATE = ["calibrate", "ur5.toml", "identification.csv", "--out", "o", "--no-figures"]


@pytest.mark.parametrize("value", ["0", "-5", "1", "true", "2.5", "1e9"])
def test_bad_n_particles_is_named(capsys, work, value):
    err = _error(capsys, CALIBRATE + ["--method", "pf-memoir", "-o", f"n_particles={value}"])
    assert "n_particles must be a whole number" in err and "pf-memoir" in err
    assert not (work / "o").exists()


def test_a_cloud_that_cannot_fit_in_memory_is_refused_with_its_size(capsys, work):
    err = _error(capsys, CALIBRATE + ["--method", "smc", "-o", "n_particles=1000000000000"])
    assert "n_particles=1,000,000,000,000 needs about" in err and "GB of memory" in err


@pytest.mark.parametrize("options, words", [
    (["measurement_std=1e300"], ["measurement_std must be between", "1e+300"]),
    (["measurement_std=1e-300"], ["measurement_std must be between", "1e-300"]),
    (["measurement_std=true"], ["measurement_std must hold numbers", "True"]),
    (["measurement_std=0.01", "measurement_covariance=[[1e-4,0,0],[0,1e-4,0],[0,0,1e-4]]"],
     ["give measurement_std or measurement_covariance, not both"]),
    (["measurement_std=0.01", "measurement_std=0.02"], ["-o measurement_std given twice"]),
    (["xtol=-1"], ["option xtol must be in (0, inf]", "-1"]),
    (["loss=3"], ["loss"]),
])
def test_bad_method_options_are_named(capsys, work, options, words):
    err = _error(capsys, CALIBRATE + [arg for option in options for arg in ("-o", option)])
    for word in words:
        assert word in err, err


def test_an_unknown_option_of_ekf_pf_is_named_for_ekf_pf(capsys, work):
    err = _error(capsys, CALIBRATE + ["--method", "ekf+pf", "-o", "n_particle=100"])
    assert "method 'ekf+pf' has no option 'n_particle' (did you mean 'n_particles'?)" in err
    assert "pf-memoir" not in err.split("its options")[0]


def test_an_empty_method_is_refused(capsys, work):
    assert "unknown method ''" in _error(capsys, CALIBRATE + ["--method", ""])


# --- issue 23: simulate ----------------------------------------------------------------------------


def test_simulate_n_identification_zero_is_refused(capsys, work):
    assert "--n-identification" in _error(capsys, ["simulate", "rs10n", "--n-identification", "0", "--out", "o"])


def test_simulate_memoir_truth_on_another_arm_suggests_realistic(capsys, work):
    err = _error(capsys, ["simulate", "ur5", "--out", "o"])
    assert "--truth realistic" in err and "Table 3" in err
    assert not (work / "o").exists()


def test_simulate_full_coverage_writes_a_campaign(capsys, work):
    assert main(["simulate", "rs10n", "--coverage", "full", "--n-identification", "8", "--n-validation", "2",
                 "--out", "full"]) == 0
    meta = json.loads((work / "full" / "identification.meta.json").read_text())
    text = json.dumps(meta)
    assert '"full"' in text and "Infinity" not in text
    from kincal.formats.dataset import read_dataset

    assert read_dataset(work / "full" / "identification.csv", "rs10n").n_poses == 8


# --- issue 23: exercises grade's limits (the types helper grader wires) --------------------------------


@pytest.mark.parametrize("text", ["inf", "nan", "0", "-1", "1e9"])
def test_time_limit_type_refuses(text):
    with pytest.raises(argparse.ArgumentTypeError):
        A.seconds(text)


@pytest.mark.parametrize("text", ["10MiB", "0", "-1GiB", "2 parsecs", "nanGiB", "1_0GiB"])
def test_memory_limit_type_refuses(text):
    with pytest.raises(argparse.ArgumentTypeError, match="--memory-limit"):
        A.memory_size(text)


def test_memory_limit_type_reads():
    assert A.memory_size("2GiB") == 2 * 1024**3 and A.memory_size("1500MB") == 1500 * 1000**2
    assert A.seconds("60") == 60.0


# --- issue 23: a good iekf calibration raises no not-converged alarm ------------------------------------


def test_a_good_iekf_calibration_is_converged(capsys, work):
    from kincal.calibration import calibrate
    from kincal.formats.dataset import read_dataset

    data = read_dataset(work / "identification.csv", "ur5")
    iekf = calibrate("ur5", data, "iekf", rng=0)
    lm = calibrate("ur5", data, "lm", rng=0)
    mask = iekf.mask
    assert np.max(np.abs(iekf.estimate - lm.estimate)[mask] / iekf.std[mask]) < 0.1  # as good as lm
    assert iekf.diagnostics.family.convergence.converged
    assert "not-converged" not in [a.code for a in iekf.alarms]
    stopped = calibrate("ur5", data, "iekf", rng=0, passes=2)  # one relinearised pass: no rate to extrapolate
    assert not stopped.diagnostics.family.convergence.converged


# --- the other number readers of the command line: -p and -o -------------------------------------------


@pytest.mark.parametrize("text", ["1_0", "[1_0, 2]", "1e999", "(0.5, 2_5)"])
def test_a_run_notebook_number_is_read_strictly(text):
    from kincal.cli.reproduce import parse_parameters

    with pytest.raises(InputError, match="-p seed must be"):
        parse_parameters([("seed", text)])


def test_run_notebook_values_still_read_as_literals():
    from kincal.cli.reproduce import parse_parameters

    assert parse_parameters([("a", "7"), ("b", "[0.5, -2e3]"), ("c", "student-t:0.01:3"), ("d", "['x_1 y', 2]")]) \
        == {"a": 7, "b": [0.5, -2000.0], "c": "student-t:0.01:3", "d": ["x_1 y", 2]}


def test_a_deeply_nested_option_is_refused_by_name():
    with pytest.raises(InputError, match="-o start: the value is nested more than 32 levels"):
        A.parse_options(["start=" + "[" * 100_000 + "]" * 100_000])
    assert A.parse_options(["prior_std={\"mm\": 2}", "n-particles=50"]) == {"prior_std": {"mm": 2}, "n_particles": 50}


def test_a_repeated_row_in_import_names_the_input_not_the_staging_copy(capsys, tmp_path, monkeypatch):
    from kincal.model.kinematics import smr_positions
    from kincal.formats.robots import load_robot

    monkeypatch.chdir(tmp_path)
    q = np.random.default_rng(1).uniform(-1, 1, (30, 6))
    q[5] = q[4]
    rows = np.hstack([q, smr_positions(load_robot("ur10"), q)])
    (tmp_path / "dup.csv").write_text("j1,j2,j3,j4,j5,j6,px,py,pz\n"
                                      + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows))
    err = _error(capsys, ["import", "ur10", "dup.csv", "--joints", "j1,j2,j3,j4,j5,j6", "--joint-unit", "rad",
                          "--position", "px,py,pz", "--out", "o"])
    assert "dup.csv: duplicate rows: data rows 5, 6" in err and ".partial" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dup.csv"]
