//! The world-file schema: every table and field with its default (the paper's values).
//!
//! Ranges (checked by validation, constants in [`super::limits`]): positions within +-1e4 m
//! (plates also where their velocity takes them by `t_final`); sizes (body box, load ball,
//! plate thickness and extents, pulley radius) within [1e-3, 1e3] m; cable radius and length at
//! most 1e3 m; masses within [1e-3, 1e4] kg; inertias within [1e-9, 1e6] kg m^2; velocities and
//! rates within +-1e3 m/s or rad/s; angles within +-100 rad; forces within +-1e5 N; `mpc.dt`
//! within [1e-3, 10] s; `simulation.step` within [1e-6, 1] s; times at most 1e5 s; at most
//! 1,000 SQP iterations, 256 plates and 256 pushes.

use super::*;
use crate::model::{Input, NU, NX, Params, State, idx};
use serde::{Deserialize, Serialize};

/// Planner's vehicle parameters (paper Table 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSpec {
    /// Quadrotor mass (kg).
    pub mass_quadrotor: f64,
    /// Load mass (kg).
    pub mass_load: f64,
    /// Quadrotor principal inertia diag (kg m^2).
    pub inertia: [f64; 3],
    /// Pulley moment of inertia (kg m^2).
    pub pulley_inertia: f64,
    /// Pulley radius (m).
    pub pulley_radius: f64,
    /// Gravity (m/s^2).
    pub gravity: f64,
    /// Quadrotor collision box size (m), used by the true-geometry audit.
    pub body_size: [f64; 3],
    /// Load ball radius (m), used by the true-geometry audit.
    pub load_radius: f64,
}

impl Default for VehicleSpec {
    fn default() -> Self {
        let p = Params::paper();
        Self {
            mass_quadrotor: p.m_q,
            mass_load: p.m_l,
            inertia: p.inertia,
            pulley_inertia: p.i_p,
            pulley_radius: p.r,
            gravity: p.g,
            body_size: [0.4, 0.4, 0.1],
            load_radius: 0.05,
        }
    }
}

impl VehicleSpec {
    /// The model parameters.
    pub fn params(&self) -> Params {
        Params {
            m_q: self.mass_quadrotor,
            m_l: self.mass_load,
            inertia: self.inertia,
            i_p: self.pulley_inertia,
            r: self.pulley_radius,
            g: self.gravity,
            force_quad: [0.0; 3],
            force_load: [0.0; 3],
            attachment_offset: [0.0; 3],
        }
    }
}

/// Cable-length bounds (eq. 16).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CableSpec {
    /// Lower bound (m).
    pub length_min: f64,
    /// Upper bound (m).
    pub length_max: f64,
    /// Cable radius for the true-geometry audit (m).
    pub radius: f64,
}

impl Default for CableSpec {
    fn default() -> Self {
        Self {
            length_min: 0.0,
            length_max: 1.0,
            radius: 0.002,
        }
    }
}

/// How each control step solves the NLP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SolverMode {
    /// Real-time iteration: one QP per control step, full step (the paper's).
    Rti,
    /// SQP iterated to convergence each step, with a line search (the paper's "without RTI").
    Converged,
}

/// Which QP backend solves the multiple-shooting QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum QpBackend {
    /// Clarabel's sparse interior-point method (the reference).
    Clarabel,
    /// The structured interior-point method with Riccati recursions.
    Riccati,
}

/// The reference input `u_des` of eq. 12.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum UDesSpec {
    /// `"hover"` (the true equilibrium, default) or `"paper"` (the paper's, `M_x = 0`).
    Named(UDesName),
    /// Explicit `[f, M_x, M_y, M_z, tau]`.
    Values([f64; NU]),
}

/// Named choices of `u_des`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum UDesName {
    /// `[(m_Q + m_L) g, -m_L r g, 0, 0, -m_L r g]`.
    Hover,
    /// `[(m_Q + m_L) g, 0, 0, 0, -m_L r g]`.
    Paper,
}

/// Optional input bounds `[lo, hi]` (the paper has none).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct InputBoundsSpec {
    /// Thrust (N).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub thrust: Option<[f64; 2]>,
    /// Roll moment (N m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub moment_x: Option<[f64; 2]>,
    /// Pitch moment (N m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub moment_y: Option<[f64; 2]>,
    /// Yaw moment (N m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub moment_z: Option<[f64; 2]>,
    /// Pulley torque (N m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pulley_torque: Option<[f64; 2]>,
    /// Largest tilt of the quadrotor, `acos(cos roll cos pitch)` (rad): a soft stage row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tilt_rad: Option<f64>,
    /// Largest body rate about each axis (rad/s): soft stage rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub body_rate_radps: Option<f64>,
}

impl InputBoundsSpec {
    /// Bounds as `(lo, hi)` arrays, infinite where unset.
    pub fn arrays(&self) -> (Input, Input) {
        let all = [
            self.thrust,
            self.moment_x,
            self.moment_y,
            self.moment_z,
            self.pulley_torque,
        ];
        let lo = std::array::from_fn(|i| all[i].map_or(f64::NEG_INFINITY, |b| b[0]));
        let hi = std::array::from_fn(|i| all[i].map_or(f64::INFINITY, |b| b[1]));
        (lo, hi)
    }
}

/// Settings of the converged-SQP mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ConvergedSpec {
    /// Maximum SQP iterations per control step.
    pub max_iterations: usize,
    /// Stop when the step's infinity norm and the shooting gaps fall below this.
    pub tolerance: f64,
}

impl Default for ConvergedSpec {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            tolerance: 1e-5,
        }
    }
}

/// MPC settings (paper sec. 3 and Table 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MpcSpec {
    /// Number of shooting intervals `N`.
    pub horizon: usize,
    /// Shooting interval and control period (s).
    pub dt: f64,
    /// `"rti"` (default) or `"converged"`.
    pub mode: SolverMode,
    /// QP backend.
    pub qp: QpBackend,
    /// Reference input.
    pub u_des: UDesSpec,
    /// `diag(Q1)`: 20 state weights then 5 input weights.
    pub stage_weights: Vec<f64>,
    /// Terminal weight `diag(L)` (20).
    pub terminal_weights: Vec<f64>,
    /// `Q2 = obstacle_weight * I`.
    pub obstacle_weight: f64,
    /// Number of cable points in the potential (paper: 11).
    pub cable_points: usize,
    /// Footprint sharpness `alpha` of eq. 13 (>= 2).
    pub alpha: f64,
    /// Footprint scale `beta` of eq. 13.
    pub beta: f64,
    /// Normal decay `gamma` of eq. 13 (1/m^2).
    pub gamma: f64,
    /// Optional input bounds.
    pub bounds: InputBoundsSpec,
    /// Converged-mode settings.
    pub converged: ConvergedSpec,
    /// Compute the stage sensitivities on two threads (off by default: sweeps already run one
    /// world per core).
    pub parallel_sensitivities: bool,
    /// RTI: solve the first control step to convergence before the real-time iterations
    /// (the paper's RTI starts from the hover guess: `false`).
    pub converge_first_step: bool,
    /// RTI: before the flight (setup, not a control step), converge the SQP at the initial
    /// state, so that the first real-time iterations start from an optimal plan instead of the
    /// hover guess (`false`: the paper's).
    pub converge_at_setup: bool,
    /// How the planner avoids the plates: the paper's potential (default), constraints on the
    /// true shapes, or both.
    pub obstacle_method: ObstacleMethod,
    /// Constraints: the smallest signed distance the plan keeps between every body and every
    /// plate, and between the load and the quadrotor's box (m).
    pub safety_margin: f64,
    /// Constraints: samples checked between two nodes (besides the nodes), so that no body
    /// passes a thin plate between them.
    pub constraint_samples: usize,
    /// Constraints: a body farther than this from a plate (m, beyond the margin) gets no row.
    pub activation_distance: f64,
    /// Constraints: the l1 penalty per metre of violation (exact once above the multipliers).
    pub constraint_penalty: f64,
    /// Estimate the constant external forces on the quadrotor and the load and plan with them
    /// (offset-free MPC, [`crate::model::estimate`]). Unset: on where the plan is constrained
    /// (`"constraints"`, `"both"`), off for the paper's `"potential"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disturbance_estimation: Option<bool>,
    /// What the cost tracks: the goal at every node (the paper's), or the route through the
    /// free space, timed (the constrained method's default). Unset: by the obstacle method.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<Reference>,
    /// Constraints: robust margins, the clearance rows tightened along the horizon by how far a
    /// bounded unknown force can push the flight (`src/ocp/robust.rs`). Unset: off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustSpec>,
    /// The time constant of the vehicle's motors (s) that the planner compensates
    /// (`src/controller/lag.rs`): each command is the one whose delivered mean over the control
    /// period is the plan's input. Unset or 0: the inputs are taken as applied at once (the
    /// paper's model).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor_time_constant_s: Option<f64>,
    /// Where the planner's model attaches the cable, from the quadrotor's centre of mass (m,
    /// body frame): the tension's moment about the centre of mass enters eq. 5
    /// (`src/model/mod.rs`). Unset: at the centre of mass (the paper's model).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attachment_offset: Option<[f64; 3]>,
}

/// `[mpc.robust]`: the bound on the forces the plan is made robust to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RobustSpec {
    /// Largest unknown force on the quadrotor, `|F_Q|` (N), varying in any way.
    pub force_quad_n: f64,
    /// Largest unknown force on the load, `|F_L|` (N).
    pub force_load_n: f64,
    /// Largest back-off of one row (m): where the tube grows wider, the row keeps this much.
    pub max_backoff_m: f64,
}

impl Default for RobustSpec {
    fn default() -> Self {
        Self {
            force_quad_n: 0.5,
            force_load_n: 0.05,
            max_backoff_m: 0.05,
        }
    }
}

/// What the planner's cost tracks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Reference {
    /// The goal state at every node (the paper's eq. 12).
    Goal,
    /// The route's pose at the node's time on a minimum-jerk clock that waits for the vehicle
    /// (the OCP's reference); the goal where there is no route.
    Route,
}

impl MpcSpec {
    /// Whether the planner estimates the disturbance forces (the option, or its default).
    pub fn disturbance_estimation(&self) -> bool {
        self.disturbance_estimation
            .unwrap_or(self.obstacle_method.constraints())
    }
}

/// How the planner avoids the plates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleMethod {
    /// The paper's potential over the cable points (eqs. 13-15).
    Potential,
    /// Signed-distance constraints on the true shapes (box, capsule, ball), linearized at the
    /// plan from parry's witness points and normal (TrajOpt's convexification).
    Constraints,
    /// Both.
    Both,
}

impl ObstacleMethod {
    /// Whether the potential is in the cost.
    pub fn potential(self) -> bool {
        self != ObstacleMethod::Constraints
    }
    /// Whether the plan is constrained on the true shapes.
    pub fn constraints(self) -> bool {
        self != ObstacleMethod::Potential
    }
}

/// The constrained method's tilt bound where a world sets none (rad): what a real vehicle
/// with a hanging load accepts (issue 17: the unbounded plans tilted 1.2-1.4 rad at take-off).
pub const GENTLE_TILT_RAD: f64 = 0.6;
/// The constrained method's body-rate bound where a world sets none (rad/s).
pub const GENTLE_BODY_RATE_RADPS: f64 = 3.0;

impl MpcSpec {
    /// The tilt bound of the plan: as set, else [`GENTLE_TILT_RAD`] for the constrained
    /// methods and none for the paper's.
    pub fn resolved_tilt(&self) -> Option<f64> {
        self.bounds.tilt_rad.or(self
            .obstacle_method
            .constraints()
            .then_some(GENTLE_TILT_RAD))
    }

    /// The body-rate bound of the plan: as set, else [`GENTLE_BODY_RATE_RADPS`] for the
    /// constrained methods and none for the paper's.
    pub fn resolved_body_rate(&self) -> Option<f64> {
        self.bounds.body_rate_radps.or(self
            .obstacle_method
            .constraints()
            .then_some(GENTLE_BODY_RATE_RADPS))
    }

    /// The clearance the route keeps: the safety margin, plus the widest back-off of the
    /// robust margins where they are on (the route must leave room for the tightened rows).
    pub fn planning_margin(&self) -> f64 {
        self.safety_margin + self.robust.as_ref().map_or(0.0, |r| r.max_backoff_m)
    }

    /// The reference the cost tracks: as set, else the route for the constrained methods and
    /// the goal for the paper's.
    pub fn resolved_reference(&self) -> Reference {
        self.reference
            .unwrap_or(if self.obstacle_method.constraints() {
                Reference::Route
            } else {
                Reference::Goal
            })
    }
}

impl Default for MpcSpec {
    fn default() -> Self {
        Self {
            horizon: 60,
            dt: 0.04,
            mode: SolverMode::Rti,
            qp: QpBackend::Riccati,
            u_des: UDesSpec::Named(UDesName::Hover),
            stage_weights: vec![
                8.0, 8.0, 8.0, 1.0, 1.0, 1.0, 20.0, 20.0, 20.0, 7.0, 7.0, 0.0, 20.0, 20.0, 20.0,
                0.0, 0.0, 0.0, 0.8, 8.0, 0.6, 1.0, 1.0, 1.0, 100.0,
            ],
            terminal_weights: vec![
                500.0, 500.0, 500.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 1.0, 1.0,
                1.0, 10.0, 10.0, 10.0, 1.0, 1.0,
            ],
            obstacle_weight: 1.8,
            cable_points: 11,
            alpha: 8.0,
            beta: 1.6,
            gamma: 50.0,
            bounds: InputBoundsSpec::default(),
            converged: ConvergedSpec::default(),
            parallel_sensitivities: false,
            converge_first_step: false,
            converge_at_setup: false,
            obstacle_method: ObstacleMethod::Potential,
            safety_margin: 0.02,
            constraint_samples: 3,
            activation_distance: 0.5,
            constraint_penalty: 1000.0,
            reference: None,
            disturbance_estimation: None,
            robust: None,
            motor_time_constant_s: None,
            attachment_offset: None,
        }
    }
}

/// A state given by its named parts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StateSpec {
    /// Load position (m).
    pub load_position: [f64; 3],
    /// Unit vector quadrotor -> load.
    pub cable_direction: [f64; 3],
    /// Roll, pitch, yaw (rad).
    pub attitude: [f64; 3],
    /// Load velocity (m/s).
    pub load_velocity: [f64; 3],
    /// Cable angular velocity (rad/s), perpendicular to the cable.
    pub cable_angular_velocity: [f64; 3],
    /// Body rates (rad/s).
    pub body_rates: [f64; 3],
    /// Cable length (m).
    pub cable_length: f64,
    /// Cable length rate (m/s).
    pub cable_length_rate: f64,
}

impl Default for StateSpec {
    fn default() -> Self {
        Self {
            load_position: [0.0, 0.0, 1.0],
            cable_direction: [0.0, 0.0, -1.0],
            attitude: [0.0; 3],
            load_velocity: [0.0; 3],
            cable_angular_velocity: [0.0; 3],
            body_rates: [0.0; 3],
            cable_length: 1.0,
            cable_length_rate: 0.0,
        }
    }
}

impl StateSpec {
    /// The 20-entry state vector.
    pub fn state(&self) -> State {
        let mut x = [0.0; NX];
        x[idx::X_L..idx::X_L + 3].copy_from_slice(&self.load_position);
        x[idx::P..idx::P + 3].copy_from_slice(&self.cable_direction);
        x[idx::PHI..idx::PHI + 3].copy_from_slice(&self.attitude);
        x[idx::V_L..idx::V_L + 3].copy_from_slice(&self.load_velocity);
        x[idx::OMEGA..idx::OMEGA + 3].copy_from_slice(&self.cable_angular_velocity);
        x[idx::BODY_RATES..idx::BODY_RATES + 3].copy_from_slice(&self.body_rates);
        x[idx::L] = self.cable_length;
        x[idx::L_DOT] = self.cable_length_rate;
        x
    }

    fn goal_default() -> Self {
        Self {
            load_position: [6.0, 0.0, 1.0],
            ..Self::default()
        }
    }
}

fn goal_default() -> StateSpec {
    StateSpec::goal_default()
}

/// One plate as written in a world file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlateSpec {
    /// Name used in reports.
    pub name: String,
    /// Axis normal to the plate: `"x"`, `"y"` or `"z"`.
    pub normal: Axis,
    /// Position along the normal (m).
    pub at: f64,
    /// Range along x `[lo, hi]` (absent when `normal = "x"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<[f64; 2]>,
    /// Range along y.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<[f64; 2]>,
    /// Range along z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<[f64; 2]>,
    /// Thickness for the true-geometry audit (m).
    #[serde(default = "default_thickness")]
    pub thickness: f64,
    /// Constant velocity (m/s), known to the planner.
    #[serde(default)]
    pub velocity: [f64; 3],
}

fn default_thickness() -> f64 {
    0.01
}

/// Obstacles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ObstaclesSpec {
    /// Rectangular plates.
    pub plates: Vec<PlateSpec>,
}

/// Which plant the closed loop runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    /// The analytic model integrated with RK4 at `step`, projected.
    Model,
    /// A rapier multibody simulation (quadrotor, spherical joint, winch prismatic joint, load).
    Rapier,
}

/// The plant's own parameters where they differ from the planner's `[vehicle]` (model error on
/// purpose). Unset fields take the planner's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PlantVehicleSpec {
    /// Quadrotor mass (kg).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_quadrotor: Option<f64>,
    /// Load mass (kg).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_load: Option<f64>,
    /// Quadrotor principal inertia (kg m^2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 3]>,
    /// Pulley moment of inertia (kg m^2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pulley_inertia: Option<f64>,
    /// Pulley radius (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pulley_radius: Option<f64>,
    /// Cable attachment point in the body frame, from the centre of mass (m). Rapier plant only.
    pub attachment_offset: [f64; 3],
    // What the planner's model leaves out (rapier plant only; each absent or zero is the
    // ideal, and absent from the resolved world so that older worlds keep their plan IDs).
    /// First-order time constant of the motors' thrust (s); 0: thrust follows the command.
    #[serde(skip_serializing_if = "is_zero")]
    pub motor_time_constant_s: f64,
    /// Arm length of the four rotors in an X layout (m, centre of mass to rotor axis); unset:
    /// no mixer, the commanded thrust and moments act as such.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotor_arm_length_m: Option<f64>,
    /// A rotor's drag torque over its thrust (m, `k_M / k_F`); needed with rotors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotor_yaw_moment_per_thrust_m: Option<f64>,
    /// Smallest thrust of one rotor (N); unset: no lower limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotor_thrust_min_n: Option<f64>,
    /// Largest thrust of one rotor (N); unset: no upper limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotor_thrust_max_n: Option<f64>,
    /// Linear drag on the quadrotor (N s/m): `F = -(k1 + k2 |v|) v`, still air.
    #[serde(skip_serializing_if = "is_zero")]
    pub drag_quadrotor_linear_ns_per_m: f64,
    /// Quadratic drag on the quadrotor (N s^2/m^2).
    #[serde(skip_serializing_if = "is_zero")]
    pub drag_quadrotor_quadratic_ns2_per_m2: f64,
    /// Linear drag on the load (N s/m).
    #[serde(skip_serializing_if = "is_zero")]
    pub drag_load_linear_ns_per_m: f64,
    /// Quadratic drag on the load (N s^2/m^2).
    #[serde(skip_serializing_if = "is_zero")]
    pub drag_load_quadratic_ns2_per_m2: f64,
    /// The cable: `"rod"` (default: the model's, it pulls and pushes) or `"rope"` (it pulls
    /// only, and goes slack).
    #[serde(skip_serializing_if = "CableModel::is_rod")]
    pub cable: CableModel,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// How the rapier plant models the cable.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, Default,
)]
#[serde(rename_all = "lowercase")]
pub enum CableModel {
    /// A rigid link on the winch's prismatic joint (the planner's model): it can push.
    #[default]
    Rod,
    /// A rope between the attachment point and the load, its length the winch's: it pulls
    /// only; while it is slack the load flies on its own.
    Rope,
}

impl CableModel {
    fn is_rod(&self) -> bool {
        *self == CableModel::Rod
    }
}

/// A push: a constant force on one body over an interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PushSpec {
    /// Start (s).
    pub t_s: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Force (N, inertial frame).
    pub force_n: [f64; 3],
    /// `"quadrotor"` or `"load"`.
    #[serde(default = "default_push_body")]
    pub body: PushBody,
}

fn default_push_body() -> PushBody {
    PushBody::Quadrotor
}

/// Which body a push acts on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum PushBody {
    /// The quadrotor.
    Quadrotor,
    /// The load.
    Load,
}

/// External disturbances on the plant (the planner does not know them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceSpec {
    /// Constant wind force on the quadrotor (N, inertial frame).
    pub wind_force_n: [f64; 3],
    /// Standard deviation of the gust force on the quadrotor, per axis (N); 0 for none.
    pub gust_std_n: f64,
    /// Correlation time of the gusts (s), a first-order Gauss-Markov process.
    pub gust_time_constant_s: f64,
    /// Pushes.
    pub pushes: Vec<PushSpec>,
}

impl DisturbanceSpec {
    /// Whether any external force acts.
    pub fn any(&self) -> bool {
        self.wind_force_n != [0.0; 3] || self.gust_std_n > 0.0 || !self.pushes.is_empty()
    }
}

/// Sensor noise (standard deviations, seeded) and delay of the state given to the planner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Load position (m).
    pub position_std_m: f64,
    /// Cable direction (per component; renormalized).
    pub direction_std: f64,
    /// Euler angles (rad).
    pub attitude_std_rad: f64,
    /// Load velocity (m/s).
    pub velocity_std_mps: f64,
    /// Cable angular velocity and body rates (rad/s).
    pub rate_std_radps: f64,
    /// Cable length (m).
    pub length_std_m: f64,
    /// Cable length rate (m/s).
    pub length_rate_std_mps: f64,
    /// Delay of the measurement, in physics steps.
    pub delay_steps: usize,
}

/// Closed-loop simulation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationSpec {
    /// Final time (s).
    pub t_final: f64,
    /// Plant integration step (s).
    pub step: f64,
    /// Plant.
    pub plant: PlantKind,
    /// Master seed of every random draw (gusts, sensor noise).
    pub seed: u64,
}

impl Default for SimulationSpec {
    fn default() -> Self {
        Self {
            t_final: 8.0,
            step: 0.001,
            plant: PlantKind::Rapier,
            seed: 0,
        }
    }
}

/// Pass/fail thresholds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GateSpec {
    /// Smallest admissible clearance (m).
    pub min_clearance_m: f64,
    /// Largest admissible final load-position error (m).
    pub goal_tolerance_m: f64,
    /// Largest admissible number of failed QPs.
    pub max_qp_failures: usize,
    /// Largest admissible planner step time (ms); unset: not checked (timings are machine-bound).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_step_ms: Option<f64>,
    /// Whether a slack cable fails the gate.
    pub fail_on_slack: bool,
    /// Most control steps whose plan accepts a violation of its soft constraints (slack above
    /// 1e-4); unset: not checked (the true clearance is the verdict on the geometry).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_constraint_violations: Option<usize>,
    /// Most control steps whose planner time exceeds the control period `mpc.dt` (a missed
    /// deadline; an external controller's reply time, measured by the tool); unset: not
    /// checked (timings are machine-bound).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_deadline_misses: Option<usize>,
}

impl Default for GateSpec {
    fn default() -> Self {
        Self {
            min_clearance_m: 0.0,
            goal_tolerance_m: 0.1,
            max_qp_failures: 5,
            max_step_ms: None,
            fail_on_slack: true,
            max_constraint_violations: None,
            max_deadline_misses: None,
        }
    }
}

/// An external controller flown in the planner's place (`[controller]`): a child process that
/// speaks the JSON-lines protocol of the controller module (`docs/controller.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// The program and its arguments; run in the world file's folder, so relative paths are
    /// the world file's.
    pub command: Vec<String>,
    /// Longest wait for any one reply (s) before the controller counts as hung (default 10).
    #[serde(default = "controller_timeout")]
    pub timeout_s: f64,
    /// What a reply later than `mpc.dt` does: `"hold"` (default, as on a vehicle: the previous
    /// input is held over the interval and the late reply dropped) or `"use"` (counted as a
    /// miss, but flown: the run no longer depends on the machine's speed).
    #[serde(default)]
    pub late: LateReply,
    /// The folder the command runs in (default: the world file's; `--controller` sets the
    /// current one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cwd: Option<std::path::PathBuf>,
}

fn controller_timeout() -> f64 {
    10.0
}

/// What a late reply of an external controller does (`controller.late`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum LateReply {
    /// The previous input is held over the interval; the late reply is dropped.
    #[default]
    Hold,
    /// The late reply is flown (still counted as a deadline miss).
    Use,
}

/// The verdict a world is expected to get.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Expect {
    /// The gate must pass (the default).
    #[default]
    Pass,
    /// The gate must fail: a failure is counted as expected, a pass fails the gate.
    Fail,
}

impl Expect {
    /// Whether it is the default.
    pub fn is_pass(&self) -> bool {
        *self == Expect::Pass
    }
}

/// A world file, with every default filled in once parsed (the resolved world).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WorldFile {
    /// Scenario name (also the default output folder).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// The verdict the world should get: `"fail"` for a world that must fail (pytest's xfail).
    #[serde(default, skip_serializing_if = "Expect::is_pass")]
    pub expect: Expect,
    /// Planner's vehicle parameters.
    #[serde(default)]
    pub vehicle: VehicleSpec,
    /// Cable-length bounds.
    #[serde(default)]
    pub cable: CableSpec,
    /// MPC settings.
    #[serde(default)]
    pub mpc: MpcSpec,
    /// Initial state.
    #[serde(default)]
    pub initial: StateSpec,
    /// Desired state `x_des`.
    #[serde(default = "goal_default")]
    pub goal: StateSpec,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: ObstaclesSpec,
    /// Closed-loop simulation.
    #[serde(default)]
    pub simulation: SimulationSpec,
    /// The plant's parameters where they differ from the planner's.
    #[serde(default)]
    pub plant_vehicle: PlantVehicleSpec,
    /// Disturbances on the plant.
    #[serde(default)]
    pub disturbances: DisturbanceSpec,
    /// Sensor noise and delay.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Pass/fail thresholds.
    #[serde(default)]
    pub gate: GateSpec,
    /// An external controller instead of the built-in planner (unset: the built-in one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerSpec>,
}
