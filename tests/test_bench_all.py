"""benchmarks/bench_all.py runs end to end (small sizes) and writes every section; bad paths are refused.

Only the structure is checked — never a time (the machines are shared).
"""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_all.py"


def test_quick_run_writes_json_and_plot(tmp_path):
    (tmp_path / "run.json").write_text(json.dumps({"command": "kincal reproduce", "jobs": 2, "notebooks_wall_s": 5.0, "runs": [
        {"name": "01_dh_modelling", "executed": True, "seconds": 7.5},
        {"name": "06_monte_carlo", "executed": False, "seconds": 0.0}]}))
    result = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--repeat", "1", "--json", "out.json",
                             "--plot", "scaling.png", "--run-json", "run.json", "--markdown", "goals.md"], cwd=tmp_path, capture_output=True,
                            text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    data = json.loads((tmp_path / "out.json").read_text())
    assert {"environment", "methods", "bootstrap_pf", "kinematics", "scaling"} <= set(data)
    rows = data["methods"]["rows"]
    for label in ("lm", "ekf", "iekf", "ukf", "smc", "ekf+pf particle_method=smc"):
        assert rows[label]["ratio"]["median"] > 0 and rows[label]["rms_mm"] > 0, label
    assert set(data["methods"]["references"]) == {"filterpy EKF", "filterpy UKF", "scipy least_squares lm"}
    assert len(data["scaling"]["particles"]["likelihood_pass_100_poses_s"]) == 3
    assert (tmp_path / "scaling.png").stat().st_size > 10_000
    assert "ratio (ours/ref)" in result.stdout
    goals = {row["figure"]: row for row in data["goals"]}
    assert goals["ekf, 100 measurements"]["goal"] == 0.004 and goals["ekf, 100 measurements"]["ratio"] > 0
    assert 0 < goals["first call (cache load)"]["value"] < 60
    assert goals["kincal reproduce notebooks (wall)"]["value"] == 5.0  # the notebook phase's wall time
    assert data["reproduce"]["notebooks_summed_s"] == 7.5  # executed notebooks only
    assert "dask-local 2 / loky --jobs 2 (wall)" not in goals and "Goals of issue 28" in result.stdout
    table = (tmp_path / "goals.md").read_text().splitlines()
    assert table[0] == "| figure | this run | goal | met |" and len(table) == 2 + len(goals)
    assert any(line.startswith("| ekf, 100 measurements | ") and "≤ 4.0 ms" in line for line in table)


def test_missing_output_folder_is_refused(tmp_path):
    result = subprocess.run([sys.executable, str(SCRIPT), "--json", str(tmp_path / "nope" / "out.json")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "does not exist" in result.stderr
