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
//! shards, margins, falsification) -> [`bench`]; [`provenance`] (versions, stable hashes) below
//! them all.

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
