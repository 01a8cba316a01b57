#!/usr/bin/env bash
# FilterPy against the generated bias filter on the same step and machine, in one run:
#   models/benches/filterpy/compare.sh
# Installs FilterPy into a virtual environment under target/, checks that both take the same step
# (mean and P to 1e-12), times the Rust filter with criterion and FilterPy with timeit (medians),
# and prints the ratio. Run it on an idle machine.
set -euo pipefail
cd "$(dirname "$0")/../../.."
venv=target/filterpy-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet filterpy==2.0.0 numpy==2.4.6
fi
values=$(cargo run --quiet --release -p models --example bias_step)
cargo bench --quiet -p models --bench ekf -- "bias filter: predict \+ range-bearing update/generated" >/dev/null 2>&1
rust=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["median"]["point_estimate"])' \
    "target/criterion/bias filter_ predict + range-bearing update/generated/new/estimates.json")
python=$("$venv/bin/python" models/benches/filterpy/bias_step.py --check "$values" | tee /dev/stderr | tail -1)
python3 -c 'import sys; r, p = map(float, sys.argv[1:]); print(f"generated {r:.0f} ns, FilterPy {p:.0f} ns a step: FilterPy is {p / r:.0f}x slower")' "$rust" "$python"
