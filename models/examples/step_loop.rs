//! The benchmark's steps (`benches/ekf.rs`, from `models::reference`) in a loop, for counting
//! instructions: unlike a time, a count under `valgrind --tool=callgrind` does not move when the
//! machine is busy, so two builds compare exactly. `docs/performance.md` gives the command and the
//! counts.
//!
//! `cargo run --release -p models --example step_loop -- CASE [steps]`, CASE one of `bias`,
//! `bias-predict` and `bias-clone` (its parts: the predict, and the copy each iteration makes),
//! `bias-hand-written`, `bias-iterated`, `bias-unscented`, `pendulum`, `pendulum-hand-written`,
//! `attitude`.

use estimator_core::{FilterKind, KalmanFilter};
use models::attitude::GravityData;
use models::pendulum::{EncoderData, PendulumInput};
use models::reference::{attitude_step, bias_step, pendulum_step};
use std::hint::black_box;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let case = args.next().unwrap_or_else(|| "bias".into());
    let steps: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10_000);
    let bias = |kind| -> Result<(), Box<dyn std::error::Error>> {
        let filter = bias_step::filters().0.with_kind(kind)?;
        for _ in 0..steps {
            let mut e = black_box(&filter).clone();
            e.predict(black_box(&bias_step::U), black_box(bias_step::DT))?;
            black_box(e.update(black_box(&bias_step::Z), black_box(&bias_step::LANDMARK))?);
            black_box(e);
        }
        Ok(())
    };
    match case.as_str() {
        "bias" => bias(FilterKind::Extended)?,
        "bias-iterated" => bias(FilterKind::Iterated { max_iterations: 3, tolerance: 1e-300 })?,
        "bias-unscented" => bias(FilterKind::UNSCENTED)?,
        "bias-predict" => {
            let filter = bias_step::filters().0;
            for _ in 0..steps {
                let mut e = black_box(&filter).clone();
                e.predict(black_box(&bias_step::U), black_box(bias_step::DT))?;
                black_box(e);
            }
        }
        "bias-clone" => {
            let filter = bias_step::filters().0;
            for _ in 0..steps {
                let e = black_box(&filter).clone();
                black_box(e);
            }
        }
        "bias-hand-written" => {
            let hand = bias_step::filters().1;
            for _ in 0..steps {
                let mut e = black_box(hand);
                e.predict(black_box(bias_step::U.v), black_box(bias_step::U.omega), black_box(bias_step::DT));
                let (z, l) = (black_box(bias_step::Z), black_box(bias_step::LANDMARK));
                black_box(e.update(z.range, z.bearing, l.xa, l.ya));
                black_box(e);
            }
        }
        "pendulum" => {
            let filter = pendulum_step::filters().0;
            for _ in 0..steps {
                let mut e = black_box(&filter).clone();
                e.predict(&PendulumInput {}, black_box(pendulum_step::DT))?;
                black_box(e.update(black_box(&pendulum_step::Z), &EncoderData {})?);
                black_box(e);
            }
        }
        "pendulum-hand-written" => {
            let hand = pendulum_step::filters().1;
            for _ in 0..steps {
                let mut e = black_box(hand);
                e.predict(black_box(pendulum_step::DT));
                black_box(e.update(black_box(pendulum_step::Z.angle)));
                black_box(e);
            }
        }
        "attitude" => {
            let filter = attitude_step::filters().0;
            for _ in 0..steps {
                let mut e = black_box(&filter).clone();
                e.predict(black_box(&attitude_step::U), black_box(attitude_step::DT))?;
                black_box(e.update(black_box(&attitude_step::Z), &GravityData {})?);
                black_box(e);
            }
        }
        other => return Err(format!("unknown case {other:?} (see the example's doc comment)").into()),
    }
    Ok(())
}
