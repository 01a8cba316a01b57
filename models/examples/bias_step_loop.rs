//! The benchmark's bias-filter step (`benches/ekf.rs`) in a loop, generated or hand-written, for
//! counting instructions: unlike a time, a count under `valgrind --tool=callgrind` does not move
//! when the machine is busy, so two builds compare exactly. `docs/performance.md` gives the
//! command and the counts.
//!
//! `cargo run --release -p models --example bias_step_loop -- generated|hand-written [steps]`

use estimator_core::KalmanFilter;
use models::reference::bias_step::{DT, LANDMARK, U, Z, filters};
use std::hint::black_box;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let which = args.next().unwrap_or_else(|| "generated".into());
    let steps: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10_000);
    let (generated, hand) = filters();
    match which.as_str() {
        "generated" => {
            for _ in 0..steps {
                let mut e = black_box(&generated).clone();
                e.predict(black_box(&U), black_box(DT))?;
                black_box(e.update(black_box(&Z), black_box(&LANDMARK))?);
                black_box(e);
            }
        }
        "hand-written" => {
            for _ in 0..steps {
                let mut e = black_box(hand);
                e.predict(black_box(U.v), black_box(U.omega), black_box(DT));
                let (z, l) = (black_box(Z), black_box(LANDMARK));
                black_box(e.update(z.range, z.bearing, l.xa, l.ya));
                black_box(e);
            }
        }
        other => return Err(format!("unknown filter {other:?}: generated or hand-written").into()),
    }
    Ok(())
}
