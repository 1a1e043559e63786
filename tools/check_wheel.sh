#!/usr/bin/env bash
# The package works from a built wheel, outside the checkout (issue 12):
# build the wheel, install it into a fresh virtual environment, then, from an empty folder,
# run `kincal fk`, `kincal calibrate` on the shipped UR5 example and the published-table loader.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install -q --upgrade pip 2>/dev/null || true
"$work/venv/bin/pip" wheel -q --no-deps -w "$work/dist" "$repo"
wheel=$(ls "$work"/dist/kincal-*.whl)
constraints=()
[ -f "$repo/constraints.txt" ] && constraints=(-c "$repo/constraints.txt")
"$work/venv/bin/pip" install -q "${constraints[@]}" "$wheel"
mkdir "$work/elsewhere" && cd "$work/elsewhere"
export PYTHONNOUSERSITE=1
location=$("$work/venv/bin/python" -c "import kincal, pathlib; print(pathlib.Path(kincal.__file__).parent)")
case "$location" in "$repo"*) echo "check_wheel: kincal was imported from the checkout ($location)" >&2; exit 1;; esac
"$work/venv/bin/kincal" fk rs10n --joints "0,-30,20,0,45,0" --angle-unit deg
"$work/venv/bin/kincal" calibrate "$repo/data/examples/ur5.toml" "$repo/data/examples/ur5-tracker/identification.csv" \
    --validate "$repo/data/examples/ur5-tracker/validation.csv" --identify base,tool,dh \
    --out calibrated -q --strict || {
    echo "check_wheel: kincal calibrate failed from the wheel" >&2; exit 1; }
test -f calibrated/robot.toml
"$work/venv/bin/python" - <<'PY'
from kincal.published import table3
from kincal.simulation.truth import memoir_deviations
t = table3()
assert t.shape == (6, 8), t.shape
assert memoir_deviations("rs10n")["alpha0"] == t.loc[1, "ekf_pf_dalpha_rad"]
print("check_wheel: published Table 3 read from the installed package:", t.shape)
PY
echo "check_wheel: OK (wheel $(basename "$wheel"), run from $work/elsewhere)"
