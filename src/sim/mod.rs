//! The closed loop: a plant the planner does not see, the MPC every `dt` with a zero-order hold,
//! and the clearance audit at every plant step.
//!
//! [`Plant`] is the seam between the planner and the physics: [`AnalyticPlant`] integrates the
//! analytic model (RK4 at `simulation.step`, projected back onto `|p| = 1`, `p . omega = 0` after
//! every step), as the paper's own simulations do.

pub mod clearance;

use crate::model::{self, Input, ModelError, Params, State, idx};
use crate::ocp::Ocp;
use crate::solver::{self, Mpc, StepInfo};
use crate::world::World;
use clearance::{ClearanceMin, PointClearance};
use serde::Serialize;
use std::time::Instant;

/// A simulated system: advanced one physics step at a time, measured as the model's 20 states.
pub trait Plant {
    /// Engine name and version for reports.
    fn engine(&self) -> String;
    /// Physics step (s).
    fn step_size(&self) -> f64;
    /// Current time (s).
    fn time(&self) -> f64;
    /// The state as the planner's model sees it.
    fn measure(&self) -> State;
    /// Advances one physics step holding `u`.
    fn advance(&mut self, u: &Input) -> Result<(), ModelError>;
}

/// The analytic model as the plant.
pub struct AnalyticPlant {
    params: Params,
    x: State,
    t: f64,
    h: f64,
}

impl AnalyticPlant {
    /// A plant at `x0` with parameters `params` and step `h`.
    pub fn new(params: Params, x0: State, h: f64) -> Self {
        Self {
            params,
            x: x0,
            t: 0.0,
            h,
        }
    }
}

impl Plant for AnalyticPlant {
    fn engine(&self) -> String {
        "analytic-model (RK4, projected)".into()
    }
    fn step_size(&self) -> f64 {
        self.h
    }
    fn time(&self) -> f64 {
        self.t
    }
    fn measure(&self) -> State {
        self.x
    }
    fn advance(&mut self, u: &Input) -> Result<(), ModelError> {
        let mut x = model::rk4(&self.params, &self.x, u, self.h)?;
        model::project(&mut x);
        self.x = x;
        self.t += self.h;
        Ok(())
    }
}

/// One control step of the closed loop.
#[derive(Clone, Debug, Serialize)]
pub struct Sample {
    /// Time at the start of the interval (s).
    pub t: f64,
    /// Measured state at `t`.
    pub x: State,
    /// Input applied over the interval.
    pub u: Input,
    /// Solver info of the step.
    pub info: StepInfo,
    /// Smallest point clearance over the interval (`None` when outside every footprint).
    pub clearance_m: Option<f64>,
}

/// How the run ended.
#[derive(Clone, Debug, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RunOutcome {
    /// Reached `t_final`.
    Completed,
    /// The plant could not be advanced (for example an Euler singularity).
    PlantFailed {
        /// Time of the failure (s).
        t_s: f64,
        /// Why.
        error: ModelError,
    },
}

/// Cable statistics.
#[derive(Clone, Debug, Serialize)]
pub struct CableStats {
    /// Shortest cable length over the run (m).
    pub min_length_m: f64,
    /// Longest cable length while any cable point is inside a plate footprint (m).
    pub max_length_in_obstacle_m: Option<f64>,
}

/// Everything a closed-loop run produced.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// Control-rate samples.
    pub samples: Vec<Sample>,
    /// State at the end.
    pub final_state: State,
    /// Time at the end (s).
    pub final_time: f64,
    /// How the run ended.
    pub outcome: RunOutcome,
    /// The paper's point clearance minimum.
    pub point_clearance: Option<ClearanceMin>,
    /// Cable statistics.
    pub cable: CableStats,
    /// Plant engine.
    pub plant_engine: String,
    /// Physics step (s).
    pub plant_step: f64,
    /// QP backend.
    pub qp_backend: String,
    /// Wall time of the planner (s).
    pub planner_wall_s: f64,
    /// Wall time of the plant (s).
    pub plant_wall_s: f64,
}

/// A controller set up from a world.
pub fn controller(world: &World) -> Mpc {
    let ocp = Ocp::from_world(world);
    let u_init = ocp.u_des;
    Mpc::new(
        ocp,
        solver::settings(world),
        solver::backend(world.spec.mpc.qp),
        &world.spec.initial.state(),
        &u_init,
    )
}

/// The plant a world asks for.
pub fn plant(world: &World) -> Box<dyn Plant> {
    let s = &world.spec.simulation;
    match s.plant {
        crate::world::PlantKind::Model => Box::new(AnalyticPlant::new(
            world.params(),
            world.spec.initial.state(),
            s.step,
        )),
    }
}

/// Runs the closed loop of a world to `t_final`.
pub fn run(world: &World, plant: &mut dyn Plant, mpc: &mut Mpc) -> RunResult {
    let dt = world.spec.mpc.dt;
    let steps = (world.spec.simulation.t_final / dt).round() as usize;
    let sub = (dt / plant.step_size()).round() as usize;
    let mut clearance = PointClearance::new(&world.plates, world.spec.mpc.cable_points);
    let mut samples = Vec::with_capacity(steps);
    let mut outcome = RunOutcome::Completed;
    let (mut planner_wall, mut plant_wall) = (0.0, 0.0);
    let x0 = plant.measure();
    let mut min_len = x0[idx::L];
    let mut max_len_in: Option<f64> = None;
    if clearance.observe(0.0, &x0) {
        max_len_in = Some(x0[idx::L]);
    }
    'outer: for i in 0..steps {
        let t = i as f64 * dt;
        let x_hat = plant.measure();
        let t0 = Instant::now();
        let (u, info) = mpc.step(t, &x_hat);
        planner_wall += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        for _ in 0..sub {
            if let Err(error) = plant.advance(&u) {
                outcome = RunOutcome::PlantFailed {
                    t_s: plant.time(),
                    error,
                };
                plant_wall += t1.elapsed().as_secs_f64();
                samples.push(Sample {
                    t,
                    x: x_hat,
                    u,
                    info,
                    clearance_m: clearance.take_interval_min(),
                });
                break 'outer;
            }
            let x = plant.measure();
            min_len = min_len.min(x[idx::L]);
            if clearance.observe(plant.time(), &x) {
                max_len_in = Some(max_len_in.map_or(x[idx::L], |m: f64| m.max(x[idx::L])));
            }
        }
        plant_wall += t1.elapsed().as_secs_f64();
        samples.push(Sample {
            t,
            x: x_hat,
            u,
            info,
            clearance_m: clearance.take_interval_min(),
        });
    }
    RunResult {
        samples,
        final_state: plant.measure(),
        final_time: plant.time(),
        outcome,
        point_clearance: clearance.min.clone(),
        cable: CableStats {
            min_length_m: min_len,
            max_length_in_obstacle_m: max_len_in,
        },
        plant_engine: plant.engine(),
        plant_step: plant.step_size(),
        qp_backend: mpc.backend_name().into(),
        planner_wall_s: planner_wall,
        plant_wall_s: plant_wall,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_plant_hovers_still() {
        let prm = Params::paper();
        let x0 = model::hanging_state([0.0, 0.0, 1.0], 1.0);
        let mut p = AnalyticPlant::new(prm.clone(), x0, 1e-3);
        for _ in 0..2000 {
            p.advance(&prm.hover_input()).unwrap();
        }
        let x = p.measure();
        assert!(
            x.iter().zip(&x0).all(|(a, b)| (a - b).abs() < 1e-12),
            "{x:?}"
        );
        assert!((p.time() - 2.0).abs() < 1e-9);
    }
}
