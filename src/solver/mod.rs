//! Gauss-Newton SQP for the multiple-shooting OCP, in two modes.
//!
//! * **RTI** (the paper's, default): per control step, one QP linearized at the shifted previous
//!   solution, full step (Diehl et al. 2002).
//! * **Converged** (the paper's "without RTI"): SQP iterations until the step and the shooting
//!   gaps are below the tolerance, each step length chosen by backtracking on the l1 merit
//!   function `phi(w) = J(w) + mu (|x_0 - x_hat|_1 + sum_k |F(x_k, u_k) - x_{k+1}|_1)`, with
//!   `mu > |lam|_inf`, and the Armijo condition `phi(w + a dw) <= phi(w) + 1e-4 a D phi`,
//!   `D phi = g^T dw - mu |c|_1`. A full-step GN-SQP cycles on this problem from the hover guess.
//!
//! The parts: [`SqpSettings`], the [`Workspace`] (all buffers, allocated once), the iteration
//! ([`Mpc::step`]), and the per-step [`StepInfo`]. A failed QP or a model singularity is a status
//! in the info: the plan then falls back to the shifted previous one.

pub mod fallback;
pub mod qp;

use crate::model::{self, Input, ModelError, NU, NX, Sensitivities, State, idx, rk4_sensitivities};
use crate::ocp::Ocp;
use crate::ocp::collision::STAGE_TAIL_NODES;
use crate::world::SolverMode;
use qp::{OcpQp, QpInfo, QpSolution, QpSolver, QpStatus};
use serde::Serialize;
use std::time::Instant;

/// Largest step of a QP solution with soft rows that the plan takes (states and inputs,
/// infinity norm): the plan of one horizon spans a few metres, newtons and radians.
const MAX_STEP: f64 = 1e3;

/// The SQP iteration cap of the convergence at setup ([`SqpSettings::converge_at_setup`]) when
/// the converged mode's cap is lower: the paper's problem takes about 52 from the hover guess.
pub const SETUP_ITERATIONS: usize = 200;

/// SQP settings.
#[derive(Clone, Debug)]
pub struct SqpSettings {
    /// RTI or converged.
    pub mode: SolverMode,
    /// Converged mode: iteration cap per control step.
    pub max_iterations: usize,
    /// Converged mode: tolerance on `|dw|_inf` and on the shooting gaps.
    pub tolerance: f64,
    /// Compute the stage sensitivities on rayon's thread pool (two halves of the horizon).
    pub parallel_sensitivities: bool,
    /// RTI: solve the first control step to convergence (converged-mode settings), so that the
    /// real-time iterations start from an optimal plan instead of the hover guess.
    pub converge_first_step: bool,
    /// RTI: [`Mpc::new`] converges the SQP at the initial state (at `t = 0`, at least
    /// [`SETUP_ITERATIONS`] iterations allowed), as a real system initializes its solver before
    /// take-off: the first control steps are then real-time iterations from an optimal plan.
    /// From the hover guess the RTI's first 10 steps are the SQP converging across the steps
    /// (6-18 QP iterations each, every later step 2-3): they were the p99 of the RTI step.
    pub converge_at_setup: bool,
    /// RTI: evaluate the NLP cost of the new plan in every step ([`StepInfo::cost`]). Off in
    /// the tool (no output reads it): it is about 0.07 ms, 6 % of an RTI step at N = 60.
    pub evaluate_cost: bool,
}

/// Outcome of one control step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStatus {
    /// The QP (every QP, in converged mode) was solved and its step taken.
    Ok,
    /// Converged mode: the iteration cap was reached first (the last iterate is used).
    NotConverged,
    /// The QP failed: the shifted previous plan is used.
    QpFailed,
    /// The model could not be evaluated along the plan: the shifted previous plan is used.
    ModelSingular,
}

impl StepStatus {
    /// Short name used in CSV and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            StepStatus::Ok => "ok",
            StepStatus::NotConverged => "not_converged",
            StepStatus::QpFailed => "qp_failed",
            StepStatus::ModelSingular => "model_singular",
        }
    }
}

/// Information about one control step (data, not an error).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct StepInfo {
    /// Outcome.
    pub status: StepStatus,
    /// Status of the last QP.
    pub qp_status: QpStatus,
    /// Model error, when `status` is `ModelSingular`.
    pub model_error: Option<ModelError>,
    /// SQP iterations (1 in RTI).
    pub sqp_iterations: usize,
    /// QP interior-point iterations, summed.
    pub qp_iterations: u32,
    /// QPs that failed in this step.
    pub qp_failures: usize,
    /// QPs whose warm start was given up for a cold start (their iterations are in
    /// `qp_iterations`).
    pub qp_cold_restarts: usize,
    /// Wall time of the whole step (ms).
    pub time_ms: f64,
    /// Of which: sensitivities and cost linearization (ms).
    pub linearize_ms: f64,
    /// Of which: QP solves (ms).
    pub qp_ms: f64,
    /// Work that does not need the measurement: the first linearization at the shifted plan
    /// and the shift (ms). In RTI it can run before the state arrives.
    pub preparation_ms: f64,
    /// Work after the measurement arrives: the QP and the step (RTI), all further SQP
    /// iterations (converged) (ms).
    pub feedback_ms: f64,
    /// NLP cost of the plan after the step (RTI: NaN unless [`SqpSettings::evaluate_cost`]).
    pub cost: f64,
    /// Largest shooting gap of the plan after the step (converged mode; RTI: of the linearization).
    pub max_gap: f64,
    /// Largest slack of the soft stage rows in the last QP's solution (the violation of the
    /// linearized constraints that the plan accepts; 0 without rows).
    pub max_slack: f64,
    /// The shift could not simulate the plan's new last node (the model was singular there),
    /// so it holds the previous one: counted in `report.json` (`solver.shift_held_steps`).
    pub shift_held: bool,
    /// Largest back-off of a clearance row in the step's last linearization (m; robust margins,
    /// `mpc.robust`; 0 without).
    pub max_backoff: f64,
    /// Rows on in the step's last QP (over all nodes; 0 without rows).
    pub qp_rows: usize,
}

impl StepInfo {
    /// A step that went well and took `time_ms`: no iterations, no failure (the start of every
    /// step's info, and the info of a controller that reports no solver).
    pub fn ok(time_ms: f64) -> Self {
        StepInfo {
            status: StepStatus::Ok,
            qp_status: QpStatus::Solved,
            model_error: None,
            sqp_iterations: 0,
            qp_iterations: 0,
            qp_failures: 0,
            qp_cold_restarts: 0,
            time_ms,
            linearize_ms: 0.0,
            qp_ms: 0.0,
            preparation_ms: 0.0,
            feedback_ms: 0.0,
            cost: f64::NAN,
            max_gap: f64::NAN,
            max_slack: 0.0,
            shift_held: false,
            max_backoff: 0.0,
            qp_rows: 0,
        }
    }
}

/// All buffers of the SQP, allocated once.
pub struct Workspace {
    /// Plan states `x_0..x_N`.
    pub x: Vec<State>,
    /// Plan inputs `u_0..u_{N-1}`.
    pub u: Vec<Input>,
    qp: OcpQp,
    sol: QpSolution,
    sens: Vec<Sensitivities>,
    x_trial: Vec<State>,
    u_trial: Vec<Input>,
    /// Deviation ellipsoids `P_0..P_N` of the robust margins (empty without them).
    tube: Vec<crate::ocp::robust::StateMatrix>,
    /// Largest back-off of the last linearization (m).
    max_backoff: f64,
    /// Which row slots were on in the last linearization, at each node's time (the bounds
    /// `qp.gd` shifted with the plan): the rows' hysteresis.
    row_was_on: Vec<bool>,
    /// Whether the plan has been linearized once (`row_was_on` holds something).
    linearized: bool,
}

/// The model predictive controller: OCP, settings, QP backend and workspace.
pub struct Mpc {
    /// The OCP.
    pub ocp: Ocp,
    /// Settings.
    pub settings: SqpSettings,
    backend: Box<dyn QpSolver + Send>,
    ws: Workspace,
    merit_mu: f64,
    started: bool,
    /// The safe action of the current breakdown, if one is under way ([`Mpc::safe_input`]).
    hover: Option<fallback::Hover>,
}

impl Mpc {
    /// The world's own planner: its OCP, SQP settings and QP backend, from its initial state
    /// with `u_des` at every node.
    pub fn of_world(world: &crate::world::World) -> Self {
        let ocp = crate::ocp::Ocp::from_world(world);
        let u_init = ocp.u_des;
        Mpc::new(
            ocp,
            settings(world),
            backend(world.spec.mpc.qp),
            &world.spec.initial.state(),
            &u_init,
        )
    }

    /// A controller whose initial plan is `x_init` held and `u_init` applied at every node.
    pub fn new(
        ocp: Ocp,
        settings: SqpSettings,
        backend: Box<dyn QpSolver + Send>,
        x_init: &State,
        u_init: &Input,
    ) -> Self {
        let n = ocp.horizon;
        let x_bounded = vec![idx::L];
        let u_bounded: Vec<usize> = (0..NU).filter(|&j| ocp.input_bounded(j)).collect();
        let ng = ocp.rows_per_node();
        let qp = if ng > 0 {
            OcpQp::with_constraints(n, x_bounded, u_bounded, ng, ocp.constraint_penalty)
        } else {
            OcpQp::new(n, x_bounded, u_bounded)
        };
        let mut backend = backend;
        // the QP workspace now, not in the first control step's time
        backend.reserve(&qp);
        let mut ws = Workspace {
            x: vec![*x_init; n + 1],
            u: vec![*u_init; n],
            qp,
            sol: QpSolution::new(n),
            sens: vec![Sensitivities::default(); n],
            x_trial: vec![*x_init; n + 1],
            u_trial: vec![*u_init; n],
            tube: if ocp.robust.is_some() {
                vec![crate::ocp::robust::StateMatrix::zeros(); n + 1]
            } else {
                Vec::new()
            },
            max_backoff: 0.0,
            row_was_on: vec![false; ng * (n + 1)],
            linearized: false,
        };
        // the constrained planner starts on its route through the free space
        if let Some(r) = &ocp.route {
            for k in 1..=n {
                ws.x[k] = r.state_at(k as f64 * ocp.dt);
            }
        }
        let mut mpc = Mpc {
            ocp,
            settings,
            backend,
            ws,
            merit_mu: 0.0,
            started: false,
            hover: None,
        };
        if mpc.settings.mode == SolverMode::Rti && mpc.settings.converge_at_setup {
            mpc.converge_at_setup(x_init);
        }
        mpc
    }

    /// The SQP converged at `x_init` at `t = 0` into the plan (and the QP backend's warm
    /// start), without a shift: the first control step linearizes at the optimum. A failed
    /// convergence leaves the initial guess.
    fn converge_at_setup(&mut self, x_init: &State) {
        let guess = (self.ws.x.clone(), self.ws.u.clone());
        let cap = self.settings.max_iterations;
        self.settings.max_iterations = cap.max(SETUP_ITERATIONS);
        let mut info = StepInfo::ok(0.0);
        self.converged(0.0, x_init, &mut info);
        self.settings.max_iterations = cap;
        if !matches!(info.status, StepStatus::Ok | StepStatus::NotConverged) {
            (self.ws.x, self.ws.u) = guess;
        }
    }

    /// Name of the QP backend.
    pub fn backend_name(&self) -> &'static str {
        self.backend.name()
    }

    /// The QP of the last SQP iteration (for cross-checks of backends).
    pub fn last_qp(&self) -> &OcpQp {
        &self.ws.qp
    }

    /// The current plan (states, inputs).
    pub fn plan(&self) -> (&[State], &[Input]) {
        (&self.ws.x, &self.ws.u)
    }

    /// One control step at time `t` from the measured state `x_hat`: returns the input to apply
    /// over the next interval and the step's info. Afterwards the plan is shifted by one interval,
    /// ready for the next step.
    pub fn step(&mut self, t: f64, x_hat: &State) -> (Input, StepInfo) {
        let start = Instant::now();
        let mut info = StepInfo::ok(0.0);
        match self.settings.mode {
            SolverMode::Rti if self.settings.converge_first_step && !self.started => {
                self.converged(t, x_hat, &mut info)
            }
            SolverMode::Rti => self.rti(t, x_hat, &mut info),
            SolverMode::Converged => self.converged(t, x_hat, &mut info),
        }
        self.started = true;
        info.max_backoff = self.ws.max_backoff;
        if matches!(info.status, StepStatus::Ok | StepStatus::NotConverged) {
            self.hover = None;
        }
        self.ocp.pace(t, x_hat);
        let u0 = self.clamped_first_input();
        let t_shift = Instant::now();
        info.shift_held = !self.shift();
        self.backend.shift();
        info.preparation_ms += t_shift.elapsed().as_secs_f64() * 1e3;
        info.time_ms = start.elapsed().as_secs_f64() * 1e3;
        if self.settings.mode == SolverMode::Converged {
            info.feedback_ms = info.time_ms - info.preparation_ms;
        }
        (u0, info)
    }

    /// The safe action while the planner is broken down: the hover controller
    /// ([`fallback::Hover`]) holding the quadrotor where the breakdown found it. The plan is
    /// moved onto the measured state held still, so that the next QP linearizes where the
    /// vehicle is rather than along a plan it left.
    pub fn safe_input(&mut self, x_hat: &State) -> Input {
        let ocp = &self.ocp;
        let hover = self.hover.get_or_insert_with(|| {
            fallback::Hover::at(ocp.params.clone(), ocp.input_lo, ocp.input_hi, x_hat)
        });
        let u = hover.input(x_hat);
        let mut still = *x_hat;
        for i in (idx::V_L..idx::V_L + 9).chain([idx::L_DOT]) {
            still[i] = 0.0;
        }
        model::project(&mut still);
        let u_hold = ocp.params.hover_input();
        self.ws.x.iter_mut().for_each(|x| *x = still);
        self.ws.u.iter_mut().for_each(|v| *v = u_hold);
        u
    }

    fn clamped_first_input(&self) -> Input {
        std::array::from_fn(|j| self.ws.u[0][j].clamp(self.ocp.input_lo[j], self.ocp.input_hi[j]))
    }

    fn rti(&mut self, t: f64, x_hat: &State, info: &mut StepInfo) {
        info.sqp_iterations = 1;
        // preparation: everything that does not need the measurement
        let t0 = Instant::now();
        let lin = self.linearize(t);
        info.linearize_ms += t0.elapsed().as_secs_f64() * 1e3;
        if let Err(e) = lin {
            info.preparation_ms += t0.elapsed().as_secs_f64() * 1e3;
            info.status = StepStatus::ModelSingular;
            info.model_error = Some(e);
            return;
        }
        // the QP's work that does not need x0 (for the Riccati backend: its first factorization)
        let tq = Instant::now();
        self.backend.prepare(&self.ws.qp);
        info.qp_ms += tq.elapsed().as_secs_f64() * 1e3;
        info.preparation_ms += t0.elapsed().as_secs_f64() * 1e3;
        // feedback: the QP with the new state
        let t1 = Instant::now();
        self.set_initial(x_hat);
        info.max_gap = self.max_gap_of_qp();
        let q = self.solve_qp(info);
        if q.status.is_usable() {
            self.apply_step(1.0);
        } else {
            info.status = StepStatus::QpFailed;
        }
        info.feedback_ms += t1.elapsed().as_secs_f64() * 1e3;
        if q.status.is_usable() && self.settings.evaluate_cost {
            info.cost = self.cost(t);
        }
    }

    fn converged(&mut self, t: f64, x_hat: &State, info: &mut StepInfo) {
        info.status = StepStatus::NotConverged;
        for _ in 0..self.settings.max_iterations {
            info.sqp_iterations += 1;
            let t0 = Instant::now();
            let lin = self.linearize(t);
            self.set_initial(x_hat);
            let dt_lin = t0.elapsed().as_secs_f64() * 1e3;
            info.linearize_ms += dt_lin;
            if info.sqp_iterations == 1 {
                info.preparation_ms += dt_lin;
            }
            let cost = match lin {
                Err(e) => {
                    info.status = StepStatus::ModelSingular;
                    info.model_error = Some(e);
                    return;
                }
                Ok(c) => c,
            };
            let q = self.solve_qp(info);
            if !q.status.is_usable() {
                info.status = StepStatus::QpFailed;
                return;
            }
            let gap = self.max_gap_of_qp();
            let step_norm = self.step_norm();
            if step_norm < self.settings.tolerance && gap < self.settings.tolerance {
                info.status = StepStatus::Ok;
                info.cost = cost;
                info.max_gap = gap;
                return;
            }
            // l1 merit line search
            let lam_max = self.ws.sol.lam.iter().map(|l| l.amax()).fold(0.0, f64::max);
            self.merit_mu = self.merit_mu.max(1.1 * lam_max + 1e-6);
            let infeas = self.infeasibility_of_qp();
            let phi0 = cost + self.merit_mu * infeas;
            let dphi = self.directional_derivative() - self.merit_mu * infeas;
            let mut alpha = 1.0;
            let mut accepted = false;
            while alpha > 1e-6 {
                if self
                    .merit_at(t, x_hat, alpha)
                    .is_ok_and(|phi| phi <= phi0 + 1e-4 * alpha * dphi.min(0.0))
                {
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                // no decrease found: stop with the current iterate
                info.cost = cost;
                info.max_gap = gap;
                return;
            }
            self.apply_step(alpha);
            info.cost = self.cost(t);
        }
    }

    /// Linearizes at the current plan into the QP; returns the plan's cost.
    fn linearize(&mut self, t: f64) -> Result<f64, ModelError> {
        let ocp = &self.ocp;
        let ws = &mut self.ws;
        let n = ocp.horizon;
        let mut cost = 0.0;
        if self.settings.parallel_sensitivities {
            use rayon::prelude::*;
            let (x, u) = (&ws.x, &ws.u);
            ws.sens
                .par_iter_mut()
                .with_min_len(n.div_ceil(2).max(1))
                .enumerate()
                .try_for_each(|(k, s)| rk4_sensitivities(&ocp.params, &x[k], &u[k], ocp.dt, s))?;
        } else {
            for k in 0..n {
                rk4_sensitivities(&ocp.params, &ws.x[k], &ws.u[k], ocp.dt, &mut ws.sens[k])?;
            }
        }
        for k in 0..n {
            let s = &ws.sens[k];
            ws.qp.a[k] = s.a;
            ws.qp.b[k] = s.b;
            for i in 0..NX {
                ws.qp.c[k][i] = s.x_next[i] - ws.x[k + 1][i];
            }
            cost += ocp.stage_gauss_newton(
                t + k as f64 * ocp.dt,
                &ws.x[k],
                &ws.u[k],
                &mut ws.qp.h[k],
                &mut ws.qp.g[k],
            );
            for j in 0..NU {
                ws.qp.u_lo[k][j] = ocp.input_lo[j] - ws.u[k][j];
                ws.qp.u_hi[k][j] = ocp.input_hi[j] - ws.u[k][j];
            }
        }
        cost += ocp.terminal_gauss_newton(
            t + n as f64 * ocp.dt,
            &ws.x[n],
            &mut ws.qp.h_n,
            &mut ws.qp.g_n,
        );
        for k in 0..=n {
            ws.qp.x_lo[k][idx::L] = ocp.length_bounds[0] - ws.x[k][idx::L];
            ws.qp.x_hi[k][idx::L] = ocp.length_bounds[1] - ws.x[k][idx::L];
        }
        if let Some(rb) = &ocp.robust {
            // the deviation ellipsoids along this linearization (x_0 is measured: none)
            ws.tube[0] = nalgebra::zero();
            for k in 0..n {
                ws.tube[k + 1] = rb.propagate(
                    &ocp.params,
                    &ws.x[k],
                    &ws.u[k],
                    &ws.qp.a[k],
                    &ws.qp.b[k],
                    ocp.dt,
                    &ws.tube[k],
                );
            }
        }
        ws.max_backoff = 0.0;
        if let Some(col) = &ocp.collision {
            let ng = ws.qp.ng;
            for (on, d) in ws.row_was_on.iter_mut().zip(&ws.qp.gd) {
                *on = d.is_finite();
            }
            // none at the first linearization, which has no rows to go by
            let was = if ws.linearized { ng } else { 0 };
            for k in 0..=n {
                // every tilt and rate row at the plan's last nodes while it has rows elsewhere
                let all_stage =
                    k + STAGE_TAIL_NODES > n && ws.qp.gd[..k * ng].iter().any(|d| d.is_finite());
                let next =
                    (k < n).then(|| (&ws.x[k + 1], &ws.qp.a[k], &ws.qp.b[k], &ws.qp.c[k], ocp.dt));
                let (rows, d) = (
                    &mut ws.qp.gc[k * ng..(k + 1) * ng],
                    &mut ws.qp.gd[k * ng..(k + 1) * ng],
                );
                let tube = ocp
                    .robust
                    .as_ref()
                    .map(|rb| (rb, &ws.tube[k], ws.tube.get(k + 1)));
                let widest = col.node_rows(
                    ocp.route.as_ref(),
                    t + k as f64 * ocp.dt,
                    k,
                    &ws.row_was_on[k * was..(k + 1) * was],
                    all_stage,
                    &ws.x[k],
                    next,
                    rows,
                    d,
                    tube,
                );
                ws.max_backoff = ws.max_backoff.max(widest);
            }
        }
        ws.linearized = true;
        Ok(cost)
    }

    /// The feedback's only new data: `dx_0 = x_hat - x_0`.
    fn set_initial(&mut self, x_hat: &State) {
        for (i, v) in x_hat.iter().enumerate() {
            self.ws.qp.x0[i] = v - self.ws.x[0][i];
        }
    }

    fn solve_qp(&mut self, info: &mut StepInfo) -> QpInfo {
        let t0 = Instant::now();
        let q = self.backend.solve(&self.ws.qp, &mut self.ws.sol);
        info.qp_ms += t0.elapsed().as_secs_f64() * 1e3;
        info.qp_iterations += q.iterations;
        info.qp_cold_restarts += usize::from(q.cold_restart);
        info.qp_status = q.status;
        info.qp_rows = self.ws.qp.gd.iter().filter(|d| d.is_finite()).count();
        if q.status.is_usable() && self.ws.qp.ng > 0 && self.step_norm() > MAX_STEP {
            // with soft rows, a solution that moves the plan by more than the world's size is
            // numerically solved and physically meaningless (an infeasible linearization bought
            // with slack); the paper's problem has no rows and keeps every solution
            info.qp_status = QpStatus::NumericalError;
            info.qp_failures += 1;
            return QpInfo {
                status: QpStatus::NumericalError,
                ..q
            };
        }
        if !q.status.is_usable() {
            info.qp_failures += 1;
        } else if self.ws.qp.ng > 0 {
            info.max_slack = self.ws.sol.max_slack();
        }
        q
    }

    fn apply_step(&mut self, alpha: f64) {
        let ws = &mut self.ws;
        for (x, d) in ws.x.iter_mut().zip(&ws.sol.dx) {
            for i in 0..NX {
                x[i] += alpha * d[i];
            }
        }
        for (u, d) in ws.u.iter_mut().zip(&ws.sol.du) {
            for j in 0..NU {
                u[j] += alpha * d[j];
            }
        }
    }

    fn max_gap_of_qp(&self) -> f64 {
        self.ws.qp.c.iter().map(|c| c.amax()).fold(0.0, f64::max)
    }

    fn infeasibility_of_qp(&self) -> f64 {
        self.ws.qp.c.iter().map(|c| c.lp_norm(1)).sum::<f64>() + self.ws.qp.x0.lp_norm(1)
    }

    fn step_norm(&self) -> f64 {
        let dx = self.ws.sol.dx.iter().map(|d| d.amax()).fold(0.0, f64::max);
        let du = self.ws.sol.du.iter().map(|d| d.amax()).fold(0.0, f64::max);
        dx.max(du)
    }

    fn directional_derivative(&self) -> f64 {
        let ws = &self.ws;
        let n = ws.qp.horizon;
        let mut d = 0.0;
        for k in 0..n {
            let g = &ws.qp.g[k];
            d += (0..NX).map(|i| g[i] * ws.sol.dx[k][i]).sum::<f64>();
            d += (0..NU).map(|j| g[NX + j] * ws.sol.du[k][j]).sum::<f64>();
        }
        d + ws.qp.g_n.dot(&ws.sol.dx[n])
    }

    /// Merit function at `w + alpha dw` (uses the trial buffers).
    fn merit_at(&mut self, t: f64, x_hat: &State, alpha: f64) -> Result<f64, ModelError> {
        let ocp = &self.ocp;
        let ws = &mut self.ws;
        let n = ocp.horizon;
        for k in 0..=n {
            for i in 0..NX {
                ws.x_trial[k][i] = ws.x[k][i] + alpha * ws.sol.dx[k][i];
            }
        }
        for k in 0..n {
            for j in 0..NU {
                ws.u_trial[k][j] = ws.u[k][j] + alpha * ws.sol.du[k][j];
            }
        }
        let mut cost = ocp.terminal_cost(t + n as f64 * ocp.dt, &ws.x_trial[n]);
        let mut infeas: f64 = (0..NX).map(|i| (ws.x_trial[0][i] - x_hat[i]).abs()).sum();
        for k in 0..n {
            cost += ocp.stage_cost(t + k as f64 * ocp.dt, &ws.x_trial[k], &ws.u_trial[k]);
            let next = model::rk4(&ocp.params, &ws.x_trial[k], &ws.u_trial[k], ocp.dt)?;
            infeas += (0..NX)
                .map(|i| (next[i] - ws.x_trial[k + 1][i]).abs())
                .sum::<f64>();
        }
        let v = cost + self.merit_mu * infeas;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ModelError::NonFinite)
        }
    }

    /// NLP cost of the current plan.
    pub fn cost(&self, t: f64) -> f64 {
        let ocp = &self.ocp;
        let n = ocp.horizon;
        (0..n)
            .map(|k| ocp.stage_cost(t + k as f64 * ocp.dt, &self.ws.x[k], &self.ws.u[k]))
            .sum::<f64>()
            + ocp.terminal_cost(t + n as f64 * ocp.dt, &self.ws.x[n])
    }

    /// Shifts the plan by one interval; the new last node is simulated with the last input.
    /// `false` when the model could not simulate the new last node, which then holds the
    /// previous one.
    fn shift(&mut self) -> bool {
        let ws = &mut self.ws;
        let n = ws.u.len();
        ws.x.rotate_left(1);
        ws.u.rotate_left(1);
        // the rows' bounds follow their nodes (the hysteresis reads which were on); the new last
        // node's are off
        let ng = ws.qp.ng;
        if ng > 0 {
            ws.qp.gd.rotate_left(ng);
            let len = ws.qp.gd.len();
            ws.qp.gd[len - ng..].fill(f64::INFINITY);
        }
        if n >= 2 {
            ws.u[n - 1] = ws.u[n - 2];
        }
        let prev = ws.x[n - 1];
        let next = model::rk4(&self.ocp.params, &prev, &ws.u[n - 1], self.ocp.dt);
        let simulated = next.is_ok();
        ws.x[n] = next.unwrap_or(prev);
        if let Some(r) = &self.ocp.route {
            // the new last node's height and cable length from the route at its progress
            r.pull(&mut ws.x[n]);
        }
        model::project(&mut ws.x[n]);
        simulated
    }
}

/// A QP backend by name.
pub fn backend(kind: crate::world::QpBackend) -> Box<dyn QpSolver + Send> {
    match kind {
        crate::world::QpBackend::Clarabel => Box::new(qp::clarabel::ClarabelQp::new()),
        crate::world::QpBackend::Riccati => Box::new(qp::riccati::RiccatiQp::new()),
    }
}

/// Settings from a world.
pub fn settings(w: &crate::world::World) -> SqpSettings {
    let m = &w.spec.mpc;
    SqpSettings {
        mode: m.mode,
        max_iterations: m.converged.max_iterations,
        tolerance: m.converged.tolerance,
        parallel_sensitivities: m.parallel_sensitivities,
        converge_first_step: m.converge_first_step,
        converge_at_setup: m.converge_at_setup,
        evaluate_cost: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;

    /// The convergence at setup is the converged first step moved out of the flight: the same
    /// first input (up to the SQP's tolerance), and the real-time iterations that follow it are
    /// short from the first step on, where from the hover guess they take 6-18 QP iterations.
    #[test]
    fn converging_at_setup_gives_the_converged_first_input_and_short_first_steps() {
        let base = World::default_world();
        let x0 = base.spec.initial.state();
        let dt = base.spec.mpc.dt;
        let mut w = base.clone();
        w.spec.mpc.converge_first_step = true;
        w.spec.mpc.converged.max_iterations = SETUP_ITERATIONS;
        let (u_conv, first) = Mpc::of_world(&w).step(0.0, &x0);
        assert!(first.sqp_iterations > 1, "{first:?}");
        let mut w = base.clone();
        w.spec.mpc.converge_at_setup = true;
        let mut at_setup = Mpc::of_world(&w);
        let mut hover = Mpc::of_world(&base);
        let mut worst = (0, 0);
        // each flies its own inputs on the planner's model
        let (mut xa, mut xh) = (x0, x0);
        for s in 0..10 {
            let t = s as f64 * dt;
            let (u, info) = at_setup.step(t, &xa);
            let (uh, info_hover) = hover.step(t, &xh);
            xa = model::rk4(&at_setup.ocp.params, &xa, &u, dt).unwrap();
            xh = model::rk4(&hover.ocp.params, &xh, &uh, dt).unwrap();
            assert_eq!(info.sqp_iterations, 1);
            if s == 0 {
                for j in 0..NU {
                    let scale = 1.0 + u_conv[j].abs();
                    assert!(
                        (u[j] - u_conv[j]).abs() < 1e-3 * scale,
                        "input {j}: {} vs converged {}",
                        u[j],
                        u_conv[j]
                    );
                }
            }
            worst.0 = worst.0.max(info.qp_iterations);
            worst.1 = worst.1.max(info_hover.qp_iterations);
        }
        println!("most QP iterations in the first 10 steps: {worst:?} (at setup, hover)");
        assert!(
            worst.0 <= 5 && worst.1 >= 2 * worst.0,
            "QP iterations in the first 10 steps: at most {} from the converged plan, {} from \
             the hover guess",
            worst.0,
            worst.1
        );
    }
}
