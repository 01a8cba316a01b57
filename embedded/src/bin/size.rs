//! A firmware image that holds `bias_ekf_step` and what it calls, nothing else: link it with
//! `--entry=bias_ekf_step` and its text size is the code a Cortex-M4F needs for one predict and
//! one update. See docs/performance.md.
#![no_std]
#![no_main]

use estimator_embedded as _;

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}
