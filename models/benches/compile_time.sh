#!/usr/bin/env bash
# The macro's expansion and compile time for a 20-state model, against the same model with
# dual-number Jacobians:   models/benches/compile_time.sh
# The model: ten masses in a chain, joined by cubic springs (RK4), the stiffness and damping
# unknown (22 augmented states), the two end positions measured. Builds a scratch crate under
# target/ that depends on estimator-core alone, as a user's would; reports the expanded size, the
# macro-expansion time (rustc -Z time-passes, through RUSTC_BOOTSTRAP) and the median of three
# release builds of the crate alone. Run it on an idle machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
dir=$root/target/compile-time-20
mkdir -p "$dir/src"
cat > "$dir/Cargo.toml" <<TOML
[package]
name = "compile-time-20"
version = "0.1.0"
edition = "2024"
[dependencies]
estimator-core = { path = "$root/estimator-core" }
[workspace]
TOML
model() { # $1: the jacobians attribute
    python3 - "$1" <<'PY'
import sys
n = 10
states = ", ".join(f"x{i}, v{i}" for i in range(n))
eqs = []
for i in range(n):
    left = f"(x{i} - x{i-1})" if i else f"x{i}"
    right = f" + k * (x{i+1} - x{i}) + 0.1 * (x{i+1} - x{i}).powi(3)" if i < n - 1 else ""
    eqs.append(f"x{i} = v{i};")
    eqs.append(f"v{i} = -k * {left} - 0.1 * {left}.powi(3){right} - c * v{i} + f * (0.3 * t{i}).sin();")
print(f"""estimator_core::model! {{
    {sys.argv[1]}
    pub model Chain {{
        states {{ {states} }}
        inputs {{ f }}
        params {{ k = 2.0, c = 0.1, {", ".join(f"t{i} = {i}.0" for i in range(n))} }}
        dynamics(rk4) {{
            {chr(10).join("            " + e for e in eqs).strip()}
        }}
        observation Ends() {{ first = x0; last = x{n-1}; }}
        filter StiffnessDamping estimates {{ k, c }}
    }}
}}

/// One predict and one update, so that the filter's code is built as a user's program builds it.
pub fn step(ekf: &mut StiffnessDamping, u: &ChainInput, z: &Ends, dt: f64) -> Result<(), estimator_core::EstimatorError> {{
    ekf.predict(u, dt)?;
    ekf.update(z, &EndsData {{}}).map(|_| ())
}}""")
PY
}
cd "$dir"
for jacobians in "" "#[jacobians(autodiff)]"; do
    model "$jacobians" > src/lib.rs
    cargo build --quiet --release 2>/dev/null || cargo build --release
    lines=$(RUSTC_BOOTSTRAP=1 cargo rustc --quiet --release -- -Zunpretty=expanded 2>/dev/null | wc -l)
    expand=$(touch src/lib.rs && RUSTC_BOOTSTRAP=1 cargo rustc --quiet --release -- -Ztime-passes 2>&1 \
        | awk '$1 == "time:" && $NF == "expand_crate" { sub(";", "", $2); print $2 }')
    builds=()
    for _ in 1 2 3; do
        touch src/lib.rs
        start=$(date +%s.%N)
        cargo build --quiet --release
        builds+=("$(python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.2f}')" "$start" "$(date +%s.%N)")")
    done
    median=$(printf '%s\n' "${builds[@]}" | sort -n | sed -n 2p)
    echo "${jacobians:-#[jacobians(symbolic)]}: ${lines} expanded lines, expansion ${expand} s, release build of the crate ${median} s (median of 3)"
done
