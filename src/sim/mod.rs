//! The closed loop: a plant the planner does not see, the MPC every `dt` with a zero-order hold,
//! and the audit at every plant step.
//!
//! [`Plant`] is the seam between the planner and the physics: [`AnalyticPlant`] integrates the
//! analytic model (RK4 at `simulation.step`, projected back onto `|p| = 1`, `p . omega = 0` after
//! every step), as the paper's own simulations do; [`rapier::RapierPlant`] is a rigid-body
//! simulation. Each physics step the loop applies the held input and the disturbances, records
//! the true state for the sensor, and audits the clearance: the paper's point clearance
//! ([`clearance`]) and the true geometry with parry ([`audit`]). Each control step it compares
//! the model's predictions with what happened ([`mismatch`]).

pub mod air;
pub mod audit;
pub mod clearance;
pub mod disturbance;
pub mod mismatch;
pub mod rapier;
pub mod rotors;

use crate::controller::{Builtin, Controller};
use crate::model::estimate::ForceEstimate;
use crate::model::{self, Input, ModelError, Params, State, idx};
use crate::solver::{Mpc, StepInfo};
use crate::world::{PlantKind, World};
use audit::{Audit, BodyMin, Collision};
use clearance::{ClearanceMin, PointClearance};
use disturbance::{Disturbances, Sensor};
use mismatch::{GroupErrors, Mismatch};
use serde::Serialize;
use std::time::Instant;

/// Poses of the bodies, for the audit.
#[derive(Clone, Copy, Debug)]
pub struct Bodies {
    /// Quadrotor centre of mass (m).
    pub quad_position: [f64; 3],
    /// Quadrotor attitude, body -> inertial (rows).
    pub quad_rotation: [[f64; 3]; 3],
    /// Cable attachment point (m).
    pub attach: [f64; 3],
    /// Load centre (m).
    pub load: [f64; 3],
}

/// External forces over one physics step (N, inertial frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ExternalForces {
    /// On the quadrotor's centre of mass.
    pub quad: [f64; 3],
    /// On the load.
    pub load: [f64; 3],
}

/// A simulated system: advanced one physics step at a time, measured as the model's 20 states.
pub trait Plant {
    /// Engine name and version for reports.
    fn engine(&self) -> String;
    /// Physics step (s).
    fn step_size(&self) -> f64;
    /// Current time (s).
    fn time(&self) -> f64;
    /// The true state, in the planner's model coordinates.
    fn measure(&self) -> State;
    /// Poses of the bodies.
    fn bodies(&self) -> Bodies;
    /// Cable tension over the last step (N).
    fn tension(&self) -> f64;
    /// Advances one physics step holding `u`, with external forces `ext`.
    fn advance(&mut self, u: &Input, ext: &ExternalForces) -> Result<(), ModelError>;
    /// The largest rotor saturation since the last call (N, summed over the rotors).
    fn take_saturation(&mut self) -> f64 {
        0.0
    }
    /// What the plant measured of itself over the run (saturation, slack intervals) for the
    /// report; `null` for a plant without rotors and rope.
    fn report(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// The analytic model as the plant, the external forces applied as the model's force parameters
/// (added to its own: validation keeps a world's disturbances for the rapier plant, the tests
/// drive this one directly).
pub struct AnalyticPlant {
    params: Params,
    x: State,
    t: f64,
    h: f64,
    tension: f64,
}

impl AnalyticPlant {
    /// A plant at `x0` with parameters `params` and step `h`.
    pub fn new(params: Params, x0: State, h: f64) -> Self {
        let tension = params.m_l * params.g;
        Self {
            params,
            x: x0,
            t: 0.0,
            h,
            tension,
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
    fn bodies(&self) -> Bodies {
        let q = model::quadrotor_position(&self.x);
        Bodies {
            quad_position: q,
            quad_rotation: model::rotation(&[
                self.x[idx::PHI],
                self.x[idx::PHI + 1],
                self.x[idx::PHI + 2],
            ]),
            attach: q,
            load: [self.x[0], self.x[1], self.x[2]],
        }
    }
    fn tension(&self) -> f64 {
        self.tension
    }
    fn advance(&mut self, u: &Input, ext: &ExternalForces) -> Result<(), ModelError> {
        let mut p = self.params.clone();
        for i in 0..3 {
            p.force_quad[i] += ext.quad[i];
            p.force_load[i] += ext.load[i];
        }
        let mut x = model::rk4(&p, &self.x, u, self.h)?;
        model::project(&mut x);
        // T = (I_p / r^2) L'' - tau / r, at the new state
        let xd = model::dynamics(&p, &x, u)?;
        self.tension = p.i_p / (p.r * p.r) * xd[idx::L_DOT] - u[4] / p.r;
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
    /// True state at `t`.
    pub x: State,
    /// The measurement given to the planner at `t`.
    pub x_measured: State,
    /// Input applied over the interval.
    pub u: Input,
    /// Solver info of the step.
    pub info: StepInfo,
    /// Smallest point clearance over the interval (`None` when outside every footprint).
    pub clearance_m: Option<f64>,
    /// Smallest true clearance per body over the interval (quadrotor, cable, load).
    pub body_clearance_m: [f64; 3],
    /// One-step model mismatch closed at `t` (per group of [`mismatch::GROUPS`]).
    pub mismatch: Option<GroupErrors>,
    /// Open-loop plan errors closed at `t`, per offset of [`mismatch::HORIZONS`] (0.4 s, 1 s,
    /// horizon end).
    pub horizon_mismatch: [Option<GroupErrors>; 3],
    /// Smallest cable tension over the interval (N).
    pub min_tension_n: f64,
    /// The plan the MPC held at `t`, for the replay: the planned (load, quadrotor) positions at
    /// about [`PLAN_NODES`] nodes spread over the horizon, its end included.
    pub plan: PlanPath,
    /// The disturbance estimate the planner used at `t` (`None` with estimation off).
    pub force_estimate: Option<ForceEstimate>,
    /// The largest rotor saturation over the interval (N, summed over the rotors).
    pub saturation_n: f64,
}

/// Nodes of the plan kept per sample (besides the first and the last).
pub const PLAN_NODES: usize = 8;

/// A plan's (load, quadrotor) positions at a few nodes, held inline: the closed loop keeps one
/// per control step without allocating.
#[derive(Clone, Copy, Debug)]
pub struct PlanPath {
    len: usize,
    nodes: [[[f64; 3]; 2]; PLAN_NODES + 2],
}

impl PlanPath {
    /// The positions at about [`PLAN_NODES`] nodes of the plan `xs`, the last included.
    pub fn of(xs: &[State]) -> Self {
        let mut p = PlanPath {
            len: 0,
            nodes: [[[0.0; 3]; 2]; PLAN_NODES + 2],
        };
        let Some(n) = xs.len().checked_sub(1) else {
            return p;
        };
        let stride = n.div_ceil(PLAN_NODES).max(1);
        let mut push = |x: &State| {
            p.nodes[p.len] = [[x[0], x[1], x[2]], model::quadrotor_position(x)];
            p.len += 1;
        };
        // at most n / stride + 1 <= PLAN_NODES + 1 nodes on the grid, then the end
        for k in (0..=n).step_by(stride) {
            push(&xs[k]);
        }
        if n % stride != 0 {
            push(&xs[n]);
        }
        p
    }
}

impl Serialize for PlanPath {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        (**self).serialize(s)
    }
}

impl std::ops::Deref for PlanPath {
    type Target = [[[f64; 3]; 2]];
    fn deref(&self) -> &Self::Target {
        &self.nodes[..self.len]
    }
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
    /// The controller failed: it did not start, crashed, hung, or wrote what is not a reply.
    ControllerFailed {
        /// Control step (0-based).
        step: usize,
        /// Time of the step (s).
        t_s: f64,
        /// What happened, with what it wrote.
        error: String,
    },
}

impl RunOutcome {
    /// Why the run stopped early, in a sentence (`None`: it completed).
    pub fn failure(&self) -> Option<String> {
        match self {
            RunOutcome::Completed => None,
            RunOutcome::PlantFailed { t_s, error } => {
                Some(format!("the plant failed at t = {t_s:.3} s: {error}"))
            }
            RunOutcome::ControllerFailed { step, t_s, error } => Some(format!(
                "the controller failed at step {step} (t = {t_s:.3} s): {error}"
            )),
        }
    }
}

/// Cable statistics.
#[derive(Clone, Debug, Serialize)]
pub struct CableStats {
    /// Shortest cable length over the run (m).
    pub min_length_m: f64,
    /// Longest cable length while any cable point is inside a plate footprint (m).
    pub max_length_in_obstacle_m: Option<f64>,
    /// Smallest tension (N).
    pub min_tension_n: f64,
    /// Intervals with tension <= 0.
    pub slack_events: Vec<SlackEvent>,
}

/// An interval of slack cable.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SlackEvent {
    /// Start (s).
    pub start_s: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Lowest tension (N).
    pub min_tension_n: f64,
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
    /// True-geometry minimum per body (quadrotor, cable, load); `None` without obstacles.
    pub body_clearance: [Option<BodyMin>; 3],
    /// The smallest distance of the load's ball to the quadrotor's box (self-collision).
    pub self_clearance: Option<BodyMin>,
    /// Collision events (with plates, and the load with the quadrotor's box).
    pub collisions: Vec<Collision>,
    /// Model mismatch summary (JSON).
    pub mismatch: serde_json::Value,
    /// Cable statistics.
    pub cable: CableStats,
    /// Plant engine.
    pub plant_engine: String,
    /// Physics step (s).
    pub plant_step: f64,
    /// QP backend.
    pub qp_backend: String,
    /// The external controller that flew (command, name and version); `None`: the built-in
    /// planner.
    pub controller: Option<String>,
    /// Per step, an external controller's reply time less its own solve time (ms).
    pub reply_overhead_ms: Vec<f64>,
    /// Wall time of the planner (s).
    pub planner_wall_s: f64,
    /// What the route's planning before the flight found (constrained planner with plates).
    pub route: Option<crate::ocp::route::RouteReport>,
    /// Steps whose QP or model broke down, flown on the fallback: the last feasible plan's
    /// next input, then the hover controller ([`crate::solver::fallback::Hover`]).
    pub fallback_steps: usize,
    /// Wall time of the plant (s).
    pub plant_wall_s: f64,
    /// Wall time of the clearance audit (s).
    pub audit_wall_s: f64,
    /// Wall time of the whole loop (s).
    pub total_wall_s: f64,
    /// When the loop started, on the wall clock (ns since the Unix epoch; `flight.mcap`'s
    /// time origin).
    pub started_unix_ns: u64,
    /// The control period `mpc.dt` (ms): each step's deadline.
    pub period_ms: f64,
    /// The disturbance estimate at the end (`None` with `mpc.disturbance_estimation` off).
    pub force_estimate: Option<ForceEstimate>,
    /// Wall time of the disturbance estimator (s; part of the planner's and the steps' times).
    pub estimator_wall_s: f64,
    /// The plant's own report ([`Plant::report`]).
    pub plant_report: serde_json::Value,
}

impl RunResult {
    /// Control steps whose planner time exceeded `fraction` of the control period.
    pub fn steps_over(&self, fraction: f64) -> usize {
        self.samples
            .iter()
            .filter(|s| s.info.time_ms > fraction * self.period_ms)
            .count()
    }

    /// The smallest true clearance of any body, with the body's index into
    /// [`audit::BODY_NAMES`]; `None` without obstacles.
    pub fn true_clearance(&self) -> Option<(usize, &BodyMin)> {
        audit::smallest(&self.body_clearance)
    }
}

/// The built-in planner set up from a world.
pub fn controller(world: &World) -> Mpc {
    crate::controller::server::planner(world)
}

/// The plant a world asks for.
pub fn plant(world: &World) -> Box<dyn Plant> {
    let s = &world.spec.simulation;
    let x0 = world.spec.initial.state();
    match s.plant {
        PlantKind::Model => Box::new(AnalyticPlant::new(world.plant_params(), x0, s.step)),
        PlantKind::Rapier => Box::new(rapier::RapierPlant::of_world(world, &x0)),
    }
}

/// The world's closed loop with its own planner and plant ([`controller`], [`plant`]), or its
/// `[controller]` (stderr to ours; one that does not start is a run failed at step 0).
pub fn simulate(world: &World) -> RunResult {
    simulate_in(world, None)
}

/// [`simulate`], an external controller's stderr to `log_dir/controller.log` where given.
pub fn simulate_in(world: &World, log_dir: Option<&std::path::Path>) -> RunResult {
    let mut plant = plant(world);
    if world.spec.controller.is_none() {
        let mut mpc = controller(world);
        return run(world, plant.as_mut(), &mut mpc);
    }
    match crate::controller::external::External::start(world, log_dir) {
        Ok(mut ext) => {
            let r = run_with(world, plant.as_mut(), &mut ext);
            ext.finish(&serde_json::json!({ "outcome": r.outcome, "verdict": null }));
            r
        }
        Err(message) => run_with(
            world,
            plant.as_mut(),
            &mut crate::controller::NotStarted(message),
        ),
    }
}

/// Runs the closed loop of a world to `t_final` with its built-in planner `mpc`.
pub fn run(world: &World, plant: &mut dyn Plant, mpc: &mut Mpc) -> RunResult {
    let h = plant.step_size();
    run_with(world, plant, &mut Builtin::new(world, mpc, h))
}

/// Runs the closed loop of a world to `t_final` with any [`Controller`]. A reply later than
/// the period is a deadline miss: counted, and where the controller
/// [holds late replies](Controller::holds_late_replies) the previous input is flown instead.
/// A controller failure ends the run ([`RunOutcome::ControllerFailed`]).
pub fn run_with(world: &World, plant: &mut dyn Plant, ctl: &mut dyn Controller) -> RunResult {
    let t_start = Instant::now();
    let started_unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let dt = world.spec.mpc.dt;
    let h = plant.step_size();
    let steps = (world.spec.simulation.t_final / dt).round() as usize;
    let sub = (dt / h).round() as usize;
    let seed = world.spec.simulation.seed;
    let mut clearance = PointClearance::new(&world.plates, world.spec.mpc.cable_points);
    let mut audit = Audit::new(world);
    let mut mismatch = Mismatch::new(world.params(), dt, h, world.spec.mpc.horizon);
    let mut disturbances = Disturbances::new(&world.spec.disturbances, seed);
    let mut sensor = Sensor::new(&world.spec.sensor, seed);
    let mut samples = Vec::with_capacity(steps);
    let mut outcome = RunOutcome::Completed;
    let (mut planner_wall, mut plant_wall, mut estimator_wall) = (0.0, 0.0, 0.0);
    let mut fallback_steps = 0usize;
    let mut last_estimate = None;
    let hold = ctl.holds_late_replies();
    let period_ms = dt * 1e3;
    // what is held before the first reply: the planner's hover
    let mut u_prev = world.params().hover_input();
    let x0 = plant.measure();
    sensor.record(&x0);
    audit.observe(0.0, &plant.bodies(), h);
    let mut min_len = x0[idx::L];
    let mut max_len_in: Option<f64> = None;
    if clearance.observe(0.0, &x0) {
        max_len_in = Some(x0[idx::L]);
    }
    let mut min_tension = f64::INFINITY;
    let mut slack: Vec<SlackEvent> = Vec::new();
    let mut open_slack: Option<SlackEvent> = None;
    'outer: for i in 0..steps {
        let t = i as f64 * dt;
        let x_true = plant.measure();
        let x_hat = sensor.measure();
        let t0 = Instant::now();
        let reply = ctl.step(i, t, &x_hat, &u_prev);
        planner_wall += t0.elapsed().as_secs_f64();
        let reply = match reply {
            Ok(r) => r,
            Err(f) => {
                outcome = RunOutcome::ControllerFailed {
                    step: f.step,
                    t_s: f.t_s,
                    error: f.message,
                };
                break 'outer;
            }
        };
        estimator_wall += reply.estimator_s;
        fallback_steps += usize::from(reply.fallback);
        let info = reply.info;
        // a late reply on a vehicle: the previous input stays on, the reply is dropped
        let u = if hold && info.time_ms > period_ms {
            u_prev
        } else {
            reply.u
        };
        u_prev = u;
        let force_estimate = reply.force_estimate;
        if force_estimate.is_some() {
            last_estimate = force_estimate;
        }
        let (mm, hm) = mismatch.control_step(i, &x_true, &u);
        mismatch.plan(i, ctl.plan());
        let plan = PlanPath::of(ctl.plan());
        let mut interval_tension = f64::INFINITY;
        let mut failed = None;
        for _ in 0..sub {
            let ext = disturbances.forces(plant.time(), h);
            let t1 = Instant::now();
            let r = plant.advance(&u, &ext);
            plant_wall += t1.elapsed().as_secs_f64();
            if let Err(error) = r {
                failed = Some(error);
                break;
            }
            let tp = plant.time();
            let x = plant.measure();
            sensor.record(&x);
            min_len = min_len.min(x[idx::L]);
            if clearance.observe(tp, &x) {
                max_len_in = Some(max_len_in.map_or(x[idx::L], |m: f64| m.max(x[idx::L])));
            }
            audit.observe(tp, &plant.bodies(), h);
            let tension = plant.tension();
            interval_tension = interval_tension.min(tension);
            min_tension = min_tension.min(tension);
            if tension <= 0.0 {
                let e = open_slack.get_or_insert(SlackEvent {
                    start_s: tp - h,
                    duration_s: 0.0,
                    min_tension_n: tension,
                });
                e.duration_s = tp - e.start_s;
                e.min_tension_n = e.min_tension_n.min(tension);
            } else if let Some(e) = open_slack.take() {
                slack.push(e);
            }
        }
        samples.push(Sample {
            t,
            x: x_true,
            x_measured: x_hat,
            u,
            info,
            clearance_m: clearance.take_interval_min(),
            body_clearance_m: audit.take_interval(),
            mismatch: mm,
            horizon_mismatch: hm,
            min_tension_n: interval_tension,
            plan,
            force_estimate,
            saturation_n: plant.take_saturation(),
        });
        if let Some(error) = failed {
            outcome = RunOutcome::PlantFailed {
                t_s: plant.time(),
                error,
            };
            break 'outer;
        }
    }
    if let Some(e) = open_slack.take() {
        slack.push(e);
    }
    audit.finish();
    RunResult {
        samples,
        final_state: plant.measure(),
        final_time: plant.time(),
        outcome,
        point_clearance: clearance.min.clone(),
        body_clearance: audit.minima.clone(),
        self_clearance: audit.self_min.clone(),
        collisions: audit.collisions.clone(),
        mismatch: mismatch.summary(),
        cable: CableStats {
            min_length_m: min_len,
            max_length_in_obstacle_m: max_len_in,
            min_tension_n: min_tension,
            slack_events: slack,
        },
        plant_engine: plant.engine(),
        plant_step: h,
        qp_backend: ctl.qp_backend(),
        controller: ctl.name(),
        reply_overhead_ms: ctl.reply_overheads_ms().to_vec(),
        planner_wall_s: planner_wall,
        route: ctl.route(),
        fallback_steps,
        plant_wall_s: plant_wall,
        audit_wall_s: audit.wall_s,
        total_wall_s: t_start.elapsed().as_secs_f64(),
        started_unix_ns,
        period_ms,
        force_estimate: last_estimate,
        estimator_wall_s: estimator_wall,
        plant_report: plant.report(),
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
            p.advance(&prm.hover_input(), &ExternalForces::default())
                .unwrap();
        }
        let x = p.measure();
        assert!(
            x.iter().zip(&x0).all(|(a, b)| (a - b).abs() < 1e-12),
            "{x:?}"
        );
        assert!((p.time() - 2.0).abs() < 1e-9);
    }
}

#[cfg(test)]
mod plan_tests {
    use super::*;

    #[test]
    fn a_plan_keeps_its_first_and_last_node_within_the_inline_capacity() {
        for n in [0usize, 1, 7, 8, 9, 17, 60, 61, 999, 1000] {
            let xs: Vec<State> = (0..=n)
                .map(|k| {
                    let mut x = [0.0; crate::model::NX];
                    x[0] = k as f64;
                    x
                })
                .collect();
            let p = PlanPath::of(&xs);
            assert!(p.len() <= PLAN_NODES + 2, "n = {n}: {}", p.len());
            assert_eq!(p[0][0][0], 0.0);
            assert_eq!(p[p.len() - 1][0][0], n as f64, "n = {n}");
            // in order, no node twice
            assert!(p.windows(2).all(|w| w[0][0][0] < w[1][0][0]), "n = {n}");
        }
    }
}
