//! quadpulley: model predictive control of a quadrotor carrying a load on a winch-driven cable,
//! after Oh, Byun and Lee, "Real-Time Trajectory Generation of a Quadrotor UAV with Load Suspended
//! from a Pulley", with an independent audit of the clearance it achieves.
//!
//! The data flows through one module per stage, each using only the ones before it (checked by
//! `tests/layout.rs`): [`model`] (eqs. 1-6, RK4: the math, which knows no files) -> [`world`]
//! (scenario files, which build the model's parameters) -> [`ocp`] (multiple-shooting cost and
//! constraints) -> [`solver`] (Gauss-Newton SQP, QP backends) -> [`controller`] (who flies: the
//! built-in planner or a child process over JSON lines) -> [`sim`] (plant, closed loop,
//! clearance) -> [`report`] (report.json, CSV, plots, output folders) -> [`sweep`] (sweeps,
//! shards, margins, falsification) -> [`mod@bench`]; [`provenance`] (versions, stable hashes) below
//! them all.
//!
//! # Running a world from Rust
//!
//! A world is parsed and checked by [`world::World::from_str`] (or `from_path`), flown by
//! [`sim::simulate`] on the world's plant, and judged by [`report::build`], whose
//! [`report::Report`] holds the verdict and every check of the gate. Units are SI, the frame
//! is inertial with z up (the conventions of the user guide, `docs/worlds.md`).
//!
//! ```
//! use quadpulley::{report, sim, world::World};
//!
//! // a short hover on the analytic model's plant, no obstacles
//! let w = World::from_str(
//!     r#"
//!     name = "hover"
//!     mpc.horizon = 20
//!     goal.load_position = [0.0, 0.0, 1.0]
//!     simulation = { t_final = 0.4, plant = "model" }
//!     "#,
//!     "hover.toml",
//! )
//! .expect("a valid world");
//! let result = sim::simulate(&w);
//! let rep = report::build(&w, &result);
//! assert_eq!(rep.verdict.as_str(), "pass");
//! for c in &rep.checks {
//!     println!("{}: {}", c.name, if c.passed { "ok" } else { "failed" });
//! }
//! ```
//!
//! `examples/run_world.rs` does the same with a world file: `cargo run --release --example
//! run_world -- worlds/paper-fig2.toml`.

pub mod bench;
pub mod controller;
pub mod model;
pub mod ocp;
pub mod provenance;
pub mod report;
pub mod sim;
pub mod solver;
pub mod sweep;
pub mod world;
