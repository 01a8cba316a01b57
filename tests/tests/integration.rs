//! The workspace's integration tests, one module per topic, linked as one test binary: each
//! binary links the whole workspace with its dependencies, so one binary builds many times faster
//! than one per file. `no_alloc` stays its own binary, since its counting allocator is global.

mod attitude_common;
mod delayed;
mod domains;
mod health;
mod identifiability;
mod iterated_smoother;
mod iterated_update;
mod linear_kalman;
mod model_language;
mod no_std_path;
mod noise_units;
mod offline;
mod product_symmetry;
mod readme;
mod recovery;
mod rejection;
mod robustness;
mod rotation;
mod rotation_domains;
mod rotation_tools;
mod simulator;
mod symbolic;
mod ui;
mod unscented;
