"""Monte Carlo engine: reproducible trials, recorded failures, cache and resume, tasks (Dask: test_study_dask)."""

import inspect
import json

import numpy as np
import pandas as pd
import pytest

from kincal.calibration import available_methods, method_function
from kincal.calibration.base import uses_field
from kincal.study import TrialCache, run_study, run_trial, trial, without_timings
from kincal.study.spec import VARIANTS, data_seed, method_seed, start_seed

TINY = dict(n_identification=12, n_validation=6)


def tiny_specs(seeds=(0, 1), labels=("lse", "ekf"), noises=("gaussian", "laplace")):
    return [trial(n, "realistic", m, seed=s, **TINY) for s in seeds for n in noises for m in labels]


class Counter:
    """A trial function counting executions per key, optionally interrupting after k."""

    def __init__(self, interrupt_after=None):
        self.calls = []
        self.interrupt_after = interrupt_after

    def __call__(self, spec):
        if self.interrupt_after is not None and len(self.calls) >= self.interrupt_after:
            raise KeyboardInterrupt("simulated interruption")
        self.calls.append(spec.key())
        return run_trial(spec)


def test_seeded_trial_is_reproducible():
    spec = trial("student-t", "memoir", "ekf", seed=3, **TINY)
    a, b = run_trial(spec), run_trial(spec)
    for record in (a, b):
        assert record["status"] == "ok", record["error"]
        record.pop("run_time_s"), record.pop("trial_time_s")
    assert a == b
    other = run_trial(spec.replace(seed=4))
    assert other["val_rms_vs_truth_mm"] != a["val_rms_vs_truth_mm"]


def test_methods_of_a_cell_share_the_campaign_and_the_start():
    specs = [trial("outliers", "realistic", label, seed=2, **TINY) for label in ("lse", "ekf", "lm")]
    assert len({data_seed(s) for s in specs}) == 1
    assert len({start_seed(s) for s in specs}) == 1
    assert len({method_seed(s) for s in specs}) == 3
    records = [run_trial(s) for s in specs]
    assert len({r["floor_vs_truth_mm"] for r in records}) == 1
    assert len({r["val_rms_before_vs_truth_mm"] for r in records}) == 1
    # a different noise model is a different campaign
    assert data_seed(specs[0].replace(noise="gaussian:0.01")) != data_seed(specs[0])


def test_keys_are_stable_and_distinguish_every_field():
    spec = trial("gaussian", "realistic", "lm-robust", seed=1, **TINY)
    assert spec.key() == trial("gaussian", "realistic", "lm-robust", seed=1, **TINY).key()
    assert json.loads(spec.options) == {"f_scale": 2.0, "loss": "soft_l1"}
    changed = [spec.replace(seed=2), spec.replace(noise="laplace:0.01"), spec.replace(truth="memoir"),
               spec.replace(n_identification=13), spec.replace(n_validation=7), spec.replace(start="perturbed:1"),
               spec.replace(options={"loss": "huber"}), spec.replace(label="lm2"), spec.replace(coverage="small")]
    assert len({s.key() for s in changed} | {spec.key()}) == len(changed) + 1


def test_start_options_exist_in_the_methods():
    # which methods take a start comes from their declarations (the spec field in the signature)
    startable = {m for m in available_methods() if uses_field(m, "start") and method_function(m).__module__.startswith("kincal.")}
    assert startable == {"ekf", "iekf", "ukf", "lm", "pf-memoir", "smc"}
    for method in startable:
        assert "start" in inspect.signature(method_function(method)).parameters
    for method, _ in VARIANTS.values():
        method_function(method)  # every variant names a registered method


def test_perturbed_start_changes_a_filter_and_is_refused_by_lse():
    base = trial("gaussian", "memoir", "ekf", seed=0, **TINY)
    nominal, perturbed = run_trial(base), run_trial(base.replace(start="perturbed:3"))
    assert nominal["status"] == perturbed["status"] == "ok"
    assert perturbed["val_rms_vs_truth_mm"] != nominal["val_rms_vs_truth_mm"]
    refused = run_trial(trial("gaussian", "memoir", "lse", seed=0, start="perturbed:3", **TINY))
    assert refused["status"] == "error" and "takes no initial value" in refused["error"]


def test_failing_method_is_recorded_not_fatal(tmp_path):
    bad = trial("gaussian", "realistic", "lm", seed=0, options={"loss": "no-such-loss"}, **TINY)
    specs = tiny_specs(seeds=(0,), noises=("gaussian",)) + [bad]
    frame = run_study(specs, cache_dir=tmp_path, progress_stream=False)
    row = frame.set_index("key").loc[bad.key()]
    assert row["status"] == "error" and row["stage"] == "calibrate"
    assert "no-such-loss" in row["error"] and np.isnan(row["ratio_vs_truth"])
    assert (frame.loc[frame.key != bad.key(), "status"] == "ok").all()
    assert np.isfinite(row["floor_vs_truth_mm"])  # what could be measured before the failure is kept


def test_interrupted_study_resumes_to_the_same_results(tmp_path):
    specs = tiny_specs()
    reference = run_study(specs, progress_stream=False)  # uninterrupted, no cache
    first = Counter(interrupt_after=3)
    with pytest.raises(KeyboardInterrupt):
        run_study(specs, cache_dir=tmp_path, trial_function=first, progress_stream=False)
    assert len(TrialCache(tmp_path)) == 3
    second = Counter()
    resumed = run_study(specs, cache_dir=tmp_path, trial_function=second, progress_stream=False)
    executed = first.calls + second.calls
    assert sorted(executed) == sorted(s.key() for s in specs)  # each trial ran exactly once
    pd.testing.assert_frame_equal(without_timings(resumed), without_timings(reference), check_exact=True)
    third = Counter()
    again = run_study(specs, cache_dir=tmp_path, trial_function=third, progress_stream=False)
    assert third.calls == []
    pd.testing.assert_frame_equal(again, resumed, check_exact=True)  # loaded from the cache, timings included


@pytest.mark.parametrize("content, complaint", [
    ('{"key": "trunc', "is not valid JSON"),
    ("[1, 2, 3]", "not an object"),
    ('"text"', "not an object"),
])
def test_a_broken_cache_record_is_named(tmp_path, content, complaint):
    from kincal.study.engine import StudyCacheError

    specs = tiny_specs(seeds=(0,), noises=("gaussian",))
    run_study(specs, cache_dir=tmp_path, progress_stream=False)
    path = TrialCache(tmp_path).path(specs[0])
    assert path.exists()
    path.write_text(content)
    with pytest.raises(StudyCacheError, match=f"{path.name}.*{complaint}.*delete it"):
        run_study(specs, cache_dir=tmp_path, progress_stream=False)
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_hand_edited_cache_record_is_detected(tmp_path):
    import json

    from kincal.study.engine import StudyCacheError

    specs = tiny_specs(seeds=(0,), noises=("gaussian",))
    run_study(specs, cache_dir=tmp_path, progress_stream=False)
    path = TrialCache(tmp_path).path(specs[0])
    record = json.loads(path.read_text())
    record["val_rms_vs_truth_mm"] = 0.001  # a better result, typed in
    path.write_text(json.dumps(record))
    with pytest.raises(StudyCacheError, match="modified after it was written"):
        run_study(specs, cache_dir=tmp_path, progress_stream=False)


def test_the_cache_is_keyed_on_the_code(tmp_path, monkeypatch):
    import kincal.study.engine as engine

    specs = tiny_specs(seeds=(0,), noises=("gaussian",))
    run_study(specs, cache_dir=tmp_path, progress_stream=False)
    assert all(TrialCache(tmp_path).path(s).name == f"{s.key()}-{engine._code(s)}.json" for s in specs)
    counter = Counter()
    run_study(specs, cache_dir=tmp_path, trial_function=counter, progress_stream=False)
    assert counter.calls == []
    monkeypatch.setattr(engine, "_code", lambda spec: "edited-method")  # the method's code changed
    counter = Counter()
    run_study(specs, cache_dir=tmp_path, trial_function=counter, progress_stream=False)
    assert sorted(counter.calls) == sorted(s.key() for s in specs)


def test_code_fingerprint_follows_the_method_module():
    from kincal.study.fingerprint import _closure, _PACKAGE_ROOT, code_fingerprint

    lm = {p.name for p in _closure(_PACKAGE_ROOT / "calibration" / "least_squares.py")}
    assert "least_squares.py" in lm and "kalman.py" not in lm and "base.py" in lm
    pipeline = {p.name for p in _closure(_PACKAGE_ROOT / "calibration" / "particle.py")}
    assert "kalman.py" in pipeline  # ekf+pf looks its EKF up by name
    assert code_fingerprint("lm") != code_fingerprint("ekf")
    assert code_fingerprint("lm") == code_fingerprint("lm")


def test_cache_that_is_a_file_is_named(tmp_path):
    from kincal.study.engine import StudyCacheError

    (tmp_path / "cache").write_text("x")
    with pytest.raises(StudyCacheError, match="cache.*is a file"):
        TrialCache(tmp_path / "cache")


def test_progress_lines_are_log_messages(caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="kincal"):
        run_study(tiny_specs(seeds=(0,)), progress_every=2, progress_stream=False)
    lines = [r.getMessage() for r in caplog.records if r.name == "kincal.study.engine"]
    assert lines[0] == "study: 4 trials, 0 from the cache, 4 to run"
    assert [line.split()[1] for line in lines[1:]] == ["2/4", "4/4"]


def test_progress_bar_goes_to_the_given_stream_and_the_library_is_silent_by_default(capfd):
    import io

    stream = io.StringIO()
    run_study(tiny_specs(seeds=(0,)), progress_stream=stream)
    assert "4/4" in stream.getvalue() and "trial" in stream.getvalue()  # tqdm's bar, in trials
    run_study(tiny_specs(seeds=(0,)))  # default: a bar only on a terminal (pytest's stderr is not one)
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == ""


def _every_kind_of_trial():
    """Every method variant on shared campaigns, a perturbed start and a smaller pose count (tiny sizes)."""
    cheap = {"smc": {"n_particles": 60, "max_moves": 3}, "pf-memoir": {"n_particles": 200},
             "ekf+pf": {"n_particles": 200}}
    specs = [trial(noise, "realistic", label, seed=seed, options=cheap.get(label), **TINY)
             for seed in (0, 1) for noise in ("gaussian", "outliers") for label in VARIANTS]
    specs += [trial("gaussian", "realistic", label, seed=0, start="perturbed:2", options=cheap.get(label), **TINY)
              for label in ("ekf", "lm", "smc")]
    specs += [trial("gaussian", "realistic", label, seed=0, n_identification=8, n_validation=6)
              for label in ("lse", "ekf")]
    return specs


def test_the_campaign_cache_changes_no_record():
    import functools

    from kincal.study.trial import clear_campaign_cache

    specs = _every_kind_of_trial()
    clear_campaign_cache()
    afresh = run_study(specs, progress_stream=False, trial_function=functools.partial(run_trial, reuse_campaign=False))
    cached = run_study(specs, progress_stream=False)
    assert (cached["status"] == "ok").all(), cached.loc[cached.status != "ok", "error"].tolist()
    pd.testing.assert_frame_equal(without_timings(cached), without_timings(afresh), check_exact=True)
    in_workers = run_study(specs, n_jobs=2, progress_stream=False)
    pd.testing.assert_frame_equal(without_timings(in_workers), without_timings(afresh), check_exact=True)


def test_a_method_cannot_change_the_campaign_the_next_one_sees(monkeypatch):
    import importlib

    from kincal.study.trial import clear_campaign_cache

    trial_module = importlib.import_module("kincal.study.trial")  # (kincal.study.trial is the spec factory)
    spec = trial("gaussian", "realistic", "lse", seed=5, **TINY)
    clear_campaign_cache()
    reference = run_trial(spec, reuse_campaign=False)
    real, vandalised = trial_module.calibrate, []

    def vandal(robot, dataset, method, **options):
        dataset.positions[...] += 1.0  # a method writing into its input
        vandalised.append(method)
        return real(robot, dataset, method, **options)

    monkeypatch.setattr(trial_module, "calibrate", vandal)
    run_trial(spec.replace(label="lse-again"))
    assert vandalised == ["lse"]
    monkeypatch.setattr(trial_module, "calibrate", real)
    again = run_trial(spec)
    for record in (reference, again):
        record.pop("run_time_s"), record.pop("trial_time_s")
    assert again == reference


def test_trials_of_a_campaign_run_together_and_share_a_task():
    from kincal.study.design import all_trials, design
    from kincal.study.engine import MAX_TRIALS_PER_TASK, TASKS_PER_WORKER, by_campaign, trial_batches
    from kincal.study.spec import campaign_key

    specs = all_trials(design("ci"))
    ordered = by_campaign(specs)
    assert sorted(s.key() for s in ordered) == sorted(s.key() for s in specs)
    keys = [campaign_key(s) for s in ordered]
    assert 1 + sum(a != b for a, b in zip(keys, keys[1:])) == len(set(keys))  # each campaign in one run
    assert len(set(keys)) < len(specs) / 4  # the methods of a cell (and its perturbed starts) share one campaign
    assert trial_batches([], 2) == []
    for workers in (1, 2, 8):
        batches = trial_batches(ordered, workers)
        assert [s.key() for b in batches for s in b] == [s.key() for s in ordered]  # every trial once, in order
        homes = {}
        for j, batch in enumerate(batches):
            for spec in batch:
                homes.setdefault(campaign_key(spec), set()).add(j)
        assert all(len(h) == 1 for h in homes.values())  # a campaign is never split
        # campaigns are merged up to the batch size; a task larger than it is one campaign
        size = max(1, min(MAX_TRIALS_PER_TASK, len(specs) // (TASKS_PER_WORKER * workers)))
        assert all(len(b) <= size or len({campaign_key(s) for s in b}) == 1 for b in batches)
        merged = [a + b for a, b in zip(batches, batches[1:])]
        assert all(len(m) > size for m in merged)  # no two neighbours that would fit in one task
    assert len(trial_batches(ordered, 8)) >= TASKS_PER_WORKER * 8


def test_chapter_6_states_the_perturbed_start_the_study_uses():
    """The chapter's description of the ``start`` sub-study quotes START_STD (it once kept the
    Kalman filters' former prior after the one default prior of issue 12 replaced it)."""
    import json
    from pathlib import Path

    from kincal.study.spec import START_STD

    notebook = json.loads((Path(__file__).parents[1] / "notebooks" / "06_monte_carlo.ipynb").read_text())
    prose = "".join("".join(c["source"]) for c in notebook["cells"] if c["cell_type"] == "markdown")
    assert f"({START_STD['mm']:g} mm, {START_STD['rad']:g} rad) standard deviations per parameter" in prose
