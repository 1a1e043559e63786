import os

# One BLAS thread per process, set before numpy loads (a user's own setting is kept).  pytest-xdist
# already runs one worker per core; each worker's OpenBLAS threads (and those of the CLI processes,
# notebook kernels and study workers the tests start, which inherit this) would then contend for
# the same cores and spin: on this project's small matrices that made the suite several times slower.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from kincal.formats.robots import rs10n  # noqa: E402
from kincal.simulation import simulate_campaign  # noqa: E402

#: The test files that take longest (measured with ``--durations``), longest first.  With
#: ``--dist loadfile`` a file runs on one worker; these are handed out first so that the many short
#: files fill the workers' tails evenly (longest-first scheduling) instead of one long file
#: starting last.  The other files follow in their usual order.
LONGEST_FILES = (
    "test_pipeline.py", "robustness/test_output_policy.py", "test_filter_reference.py", "test_grading.py",
    "robustness/test_wrong_results.py", "test_figure_layout.py", "robustness/test_io_policy.py",
    "test_study_engine.py", "robustness/test_interruptions.py", "test_ur10_validate.py",
    "robustness/test_notebook_parameters.py", "test_ur10.py", "test_simulation_configurations.py",
    "test_grading_class.py", "test_planning.py", "test_cli_calibrate_arm.py", "test_exercises_checking.py",
    "test_bench_all.py",
)


def pytest_configure(config):
    # hypothesis creates its example database, <where pytest runs>/.hypothesis, when a property test
    # first runs.  Under pytest-xdist that happens on one worker while another may be comparing the
    # repository's top-level listing before and after a command (tests/robustness/test_output_policy.py):
    # create it before any test runs.
    (Path.cwd() / ".hypothesis").mkdir(exist_ok=True)
    # xdist hands files out in the collection order below rather than by their number of tests.
    if getattr(config.option, "loadscopereorder", False):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(items):
    tests = Path(__file__).parent
    rank = {tests / name: i for i, name in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path, len(rank)))  # stable: the rest keep their order


@pytest.fixture(scope="session")
def robot():
    return rs10n()


def campaign(robot, seed, n=100, noise_std=0.01):
    """A ``realistic`` simulated campaign: identification and validation sets and the true deviations."""
    noise = f"gaussian:{noise_std}" if noise_std > 0 else "none"
    ident, valid = simulate_campaign(robot, truth="realistic", n_identification=n, n_validation=n,
                                     noise=noise, rng=np.random.default_rng(seed))
    truth = np.array([ident.truth["deviations"][name] for name in robot.parameter_names])
    return ident, valid, truth
