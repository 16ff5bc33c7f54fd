//! The controller seam: what the closed loop asks of whoever flies the vehicle, once per
//! control step. It sits between [`crate::solver`] and [`crate::sim`] because the built-in
//! planner ([`Builtin`], our [`Mpc`] with its disturbance estimator and fallback) is one of its
//! implementations and the closed loop (`sim::run_with`) is its one caller: the loop
//! knows a [`Controller`], not a solver.
//!
//! The other implementation is [`external::External`], a child process in any language that
//! speaks the JSON-lines protocol of [`protocol`]; [`server`] is the other end of that protocol
//! for the built-in planner (`quadpulley controller`), so a run through the protocol can be
//! compared bit for bit with the in-process one.

pub mod external;
pub mod lag;
pub mod protocol;
pub mod server;

use crate::model::estimate::{DisturbanceEstimator, ForceEstimate, MeasurementNoise};
use crate::model::{self, Input, State};
use crate::ocp::Ocp;
use crate::solver::{Mpc, StepInfo, StepStatus};
use crate::world::World;

/// One control step's answer.
#[derive(Clone, Copy, Debug)]
pub struct Reply {
    /// The input to hold over the next interval.
    pub u: Input,
    /// Solver information (timings in ms; `time_ms` is the step's deadline time).
    pub info: StepInfo,
    /// The disturbance estimate used (built-in planner with estimation on).
    pub force_estimate: Option<ForceEstimate>,
    /// Wall time of the estimator (s; part of `info.time_ms`).
    pub estimator_s: f64,
    /// The step was flown on the fallback (the planner broke down).
    pub fallback: bool,
}

/// A controller failure that ends the run (crash, hang, garbage, non-finite inputs).
#[derive(Clone, Debug, PartialEq)]
pub struct Failure {
    /// Control step (0-based).
    pub step: usize,
    /// Time of the step (s).
    pub t_s: f64,
    /// What happened, with what the controller wrote (truncated).
    pub message: String,
}

/// Whoever flies the vehicle in the closed loop.
pub trait Controller {
    /// The controller's name for reports (`None`: the built-in planner, named from the world).
    fn name(&self) -> Option<String>;
    /// The QP backend for reports.
    fn qp_backend(&self) -> String;
    /// Control step `k` at time `t` from the measured state `x` (the sensor's output);
    /// `u_applied` is the input flown over the last interval (held where a reply was late).
    fn step(&mut self, k: usize, t: f64, x: &State, u_applied: &Input) -> Result<Reply, Failure>;
    /// The plan after the last step: predicted states at `t + dt, t + 2 dt, ...` (empty when
    /// the controller gives none).
    fn plan(&self) -> &[State];
    /// Whether a reply later than the control period is dropped and the previous input held
    /// (an external controller, as on a vehicle); `false`: counted, flown (our in-process
    /// planner, so that a run does not depend on the machine's speed).
    fn holds_late_replies(&self) -> bool {
        false
    }
    /// Per step, the reply's time less the controller's own `solve_ms`: what the protocol
    /// costs (empty in process, or where the controller gives no solve time).
    fn reply_overheads_ms(&self) -> &[f64] {
        &[]
    }
    /// What the route search before the flight found.
    fn route(&self) -> Option<crate::ocp::route::RouteReport> {
        None
    }
    /// The run is over: `summary` is the outcome (and the verdict where known).
    fn finish(&mut self, _summary: &serde_json::Value) {}
}

/// The built-in planner as a [`Controller`]: the MPC, the disturbance estimator of
/// offset-free MPC (`mpc.disturbance_estimation`), and the fallback where the QP or the model
/// breaks down (the last feasible plan's next input once, then the hover controller).
pub struct Builtin<'a> {
    /// The MPC.
    pub mpc: &'a mut Mpc,
    estimator: Option<Offset>,
    motors: Option<lag::MotorLag>,
    broken_run: usize,
}

impl<'a> Builtin<'a> {
    /// The planner `mpc` of `world`, whose plant steps `h` (s; the sensor's delay unit).
    pub fn new(world: &World, mpc: &'a mut Mpc, h: f64) -> Self {
        let estimator = estimator(world, mpc, h);
        let m = &world.spec.mpc;
        let motors = m.motor_time_constant_s.filter(|&tau| tau > 0.0).map(|tau| {
            let o = &mpc.ocp;
            lag::MotorLag::new(tau, m.dt, &o.u_des, &o.input_lo, &o.input_hi)
        });
        Builtin {
            mpc,
            estimator,
            motors,
            broken_run: 0,
        }
    }
}

impl Controller for Builtin<'_> {
    fn name(&self) -> Option<String> {
        None
    }
    fn qp_backend(&self) -> String {
        self.mpc.backend_name().into()
    }
    fn step(&mut self, _k: usize, t: f64, x_hat: &State, _u: &Input) -> Result<Reply, Failure> {
        let t0 = std::time::Instant::now();
        // offset-free MPC: the estimate into the planner's model and rest target (its time
        // is part of the step's)
        let force_estimate = self
            .estimator
            .as_mut()
            .map(|e| e.step(&mut self.mpc.ocp, x_hat));
        let estimator_s = t0.elapsed().as_secs_f64();
        let (u, mut info) = self.mpc.step(t, x_hat);
        info.time_ms += estimator_s * 1e3;
        // where the QP or the model breaks down: the last feasible plan's next input (what
        // the step returns then, from the shifted plan) once, then the hover controller
        let fallback = matches!(
            info.status,
            StepStatus::QpFailed | StepStatus::ModelSingular
        );
        let u = if fallback {
            self.broken_run += 1;
            if self.broken_run == 1 {
                u
            } else {
                self.mpc.safe_input(x_hat)
            }
        } else {
            self.broken_run = 0;
            u
        };
        // lagging motors: the command whose delivered mean is the plan's input; the
        // estimator is told what is delivered
        let (u, delivered) = match self.motors.as_mut() {
            Some(m) => m.command(&u),
            None => (u, u),
        };
        if let Some(e) = self.estimator.as_mut() {
            e.estimator.push_input(&delivered);
        }
        Ok(Reply {
            u,
            info,
            force_estimate,
            estimator_s,
            fallback,
        })
    }
    fn plan(&self) -> &[State] {
        self.mpc.plan().0
    }
    fn route(&self) -> Option<crate::ocp::route::RouteReport> {
        self.mpc.ocp.route_report.clone()
    }
}

/// The estimator of a run and the planner's target without forces.
struct Offset {
    estimator: DisturbanceEstimator,
    x_des: State,
    u_des: Input,
}

impl Offset {
    /// Updates the estimate from `y` and writes it into the planner's model and target.
    fn step(&mut self, ocp: &mut Ocp, y: &State) -> ForceEstimate {
        self.estimator.update(y);
        self.estimator.write_forces(&mut ocp.params);
        (ocp.x_des, ocp.u_des) =
            model::estimate::shift_target(&ocp.params, &self.x_des, &self.u_des);
        self.estimator.estimate()
    }
}

/// The world's disturbance estimator, where `mpc.disturbance_estimation` is on.
fn estimator(world: &World, mpc: &Mpc, h: f64) -> Option<Offset> {
    let m = &world.spec.mpc;
    if !m.disturbance_estimation() {
        return None;
    }
    let s = &world.spec.sensor;
    let noise = MeasurementNoise {
        velocity_mps: s.velocity_std_mps,
        rate_radps: s.rate_std_radps,
        length_rate_mps: s.length_rate_std_mps,
    };
    Some(Offset {
        estimator: DisturbanceEstimator::new(
            &mpc.ocp.params,
            m.dt,
            s.delay_steps as f64 * h,
            noise,
            &mpc.ocp.u_des,
        ),
        x_des: mpc.ocp.x_des,
        u_des: mpc.ocp.u_des,
    })
}

/// A controller that could not be started: every step fails with why (a sweep's run records
/// it as its error and the sweep goes on).
pub struct NotStarted(pub String);

impl Controller for NotStarted {
    fn name(&self) -> Option<String> {
        Some("external controller (not started)".into())
    }
    fn qp_backend(&self) -> String {
        "external".into()
    }
    fn step(&mut self, k: usize, t: f64, _x: &State, _u: &Input) -> Result<Reply, Failure> {
        Err(Failure {
            step: k,
            t_s: t,
            message: self.0.clone(),
        })
    }
    fn plan(&self) -> &[State] {
        &[]
    }
}
