//! World files: one scenario each (vehicle, cable, MPC settings, start and goal, obstacles,
//! simulation and gate thresholds), in TOML.
//!
//! Every field has a default, the paper's value (Table 2 with the errata of
//! `conventions.md`), except `name`. Unknown fields are errors. Every error names the file, the line
//! and column, and the dotted path of the field, and says why. The parsed [`WorldFile`] with its
//! defaults filled in is the *resolved* world recorded in every output.
//!
//! The paper's Fig. 2 scenario is built in ([`DEFAULT_WORLD`], also `worlds/paper-fig2.toml`).

mod obstacle;

/// What one run may ask of the machine, checked before any work. Memory grows with the control
/// steps (one sample each), the physics steps (the sensor's delay line) and the horizon
/// (the QP's stages); time with control steps x horizon x cable points.
pub mod limits {
    /// Largest `mpc.horizon` (the paper's is 60).
    pub const MAX_HORIZON: usize = 1_000;
    /// Largest `mpc.cable_points` (the paper's is 11).
    pub const MAX_CABLE_POINTS: usize = 1_000;
    /// Most control steps of one run (`t_final / dt`; 4,000 s at the paper's 0.04 s).
    pub const MAX_CONTROL_STEPS: usize = 100_000;
    /// Most physics steps of one run (`t_final / step`; 1,000 s at 1 ms).
    pub const MAX_PHYSICS_STEPS: usize = 1_000_000;
    /// Largest control steps x horizon x (1 + cable points / 20): about 10 minutes of RTI
    /// steps on the project's machine (the paper's Fig. 2 run is 19,800).
    pub const MAX_WORK: f64 = 2.0e7;
}

pub use obstacle::{Axis, Plate};

use crate::model::{self, Input, NU, NX, Params, State, idx};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The built-in default world: the paper's Fig. 2 tunnel.
pub const DEFAULT_WORLD: &str = include_str!("../../worlds/paper-fig2.toml");
/// Name shown for the built-in world in error messages.
pub const DEFAULT_WORLD_NAME: &str = "<built-in paper-fig2>";

/// A world-file error: where, which field, and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}:{}: field `{field}`: {message}", location(*.line, *.column))]
pub struct WorldError {
    /// File name (or `<built-in ...>`).
    pub file: String,
    /// 1-based line, when the field is in the file.
    pub line: Option<usize>,
    /// 1-based column, when the field is in the file.
    pub column: Option<usize>,
    /// Dotted path of the field (`mpc.horizon`, `obstacles.plates[1].at`), or `<file>`.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl WorldError {
    /// An error about `field` of the TOML `text` read from `file`, located by the field's path.
    pub fn at(text: &str, file: &str, field: &str, message: String) -> Self {
        let (line, column) = locate(text, field).map_or((None, None), |(l, c)| (Some(l), Some(c)));
        WorldError {
            file: file.into(),
            line,
            column,
            field: field.into(),
            message,
        }
    }
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("{l}:{c}"),
        (Some(l), None) => format!("{l}"),
        _ => "-".to_string(),
    }
}

/// Planner's vehicle parameters (paper Table 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
        }
    }
}

/// Cable-length bounds (eq. 16).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverMode {
    /// Real-time iteration: one QP per control step, full step (the paper's).
    Rti,
    /// SQP iterated to convergence each step, with a line search (the paper's "without RTI").
    Converged,
}

/// Which QP backend solves the multiple-shooting QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QpBackend {
    /// Clarabel's sparse interior-point method (the reference).
    Clarabel,
    /// The structured interior-point method with Riccati recursions.
    Riccati,
}

/// The reference input `u_des` of eq. 12.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum UDesSpec {
    /// `"hover"` (the true equilibrium, default) or `"paper"` (the paper's, `M_x = 0`).
    Named(UDesName),
    /// Explicit `[f, M_x, M_y, M_z, tau]`.
    Values([f64; NU]),
}

/// Named choices of `u_des`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UDesName {
    /// `[(m_Q + m_L) g, -m_L r g, 0, 0, -m_L r g]`.
    Hover,
    /// `[(m_Q + m_L) g, 0, 0, 0, -m_L r g]`.
    Paper,
}

/// Optional input bounds `[lo, hi]` (the paper has none).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
}

/// How the planner avoids the plates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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
            obstacle_method: ObstacleMethod::Potential,
            safety_margin: 0.02,
            constraint_samples: 3,
            activation_distance: 0.5,
            constraint_penalty: 1000.0,
        }
    }
}

/// A state given by its named parts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ObstaclesSpec {
    /// Rectangular plates.
    pub plates: Vec<PlateSpec>,
}

/// Which plant the closed loop runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    /// The analytic model integrated with RK4 at `step`, projected.
    Model,
    /// A rapier multibody simulation (quadrotor, spherical joint, winch prismatic joint, load).
    Rapier,
}

/// The plant's own parameters where they differ from the planner's `[vehicle]` (model error on
/// purpose). Unset fields take the planner's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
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
}

/// A push: a constant force on one body over an interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PushBody {
    /// The quadrotor.
    Quadrotor,
    /// The load.
    Load,
}

/// External disturbances on the plant (the planner does not know them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
        }
    }
}

/// A world file, with every default filled in once parsed (the resolved world).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldFile {
    /// Scenario name (also the default output folder).
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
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
}

/// A validated world, ready to run.
#[derive(Clone, Debug)]
pub struct World {
    /// The resolved file contents.
    pub spec: WorldFile,
    /// Where it came from.
    pub source: String,
    /// Resolved plates.
    pub plates: Vec<Plate>,
}

impl World {
    /// The built-in paper world.
    pub fn default_world() -> Self {
        Self::from_str(DEFAULT_WORLD, DEFAULT_WORLD_NAME).expect("the built-in world is valid")
    }

    /// Reads and validates a world file.
    pub fn from_path(path: &Path) -> Result<Self, WorldError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| WorldError {
            file: file.clone(),
            line: None,
            column: None,
            field: "<file>".into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_str(&text, &file)
    }

    /// Parses and validates world-file text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<Self, WorldError> {
        if toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("base")) {
            return Err(WorldError::at(
                text,
                file,
                "base",
                "this is a sweep file, not a world: give it to `quadpulley sweep` (or `plan`, `check`, `run --from-sweep FILE --id ID`)".into(),
            ));
        }
        let spec: WorldFile = toml::from_str(text).map_err(|e| parse_error(text, file, &e))?;
        Self::from_spec(spec, text, file)
    }

    /// Validates an already-parsed spec; `text` is used to locate fields in errors.
    pub fn from_spec(spec: WorldFile, text: &str, file: &str) -> Result<Self, WorldError> {
        let err = |field: &str, message: String| WorldError::at(text, file, field, message);
        validate(&spec).map_err(|(f, m)| err(&f, m))?;
        let plates = resolve_plates(&spec).map_err(|(f, m)| err(&f, m))?;
        let world = World {
            spec,
            source: file.into(),
            plates,
        };
        check_start_clear(&world).map_err(|(f, m)| err(&f, m))?;
        Ok(world)
    }

    /// Planner parameters.
    pub fn params(&self) -> Params {
        self.spec.vehicle.params()
    }

    /// The plant's parameters: the planner's, with `[plant_vehicle]` applied.
    pub fn plant_params(&self) -> Params {
        let mut p = self.params();
        let o = &self.spec.plant_vehicle;
        p.m_q = o.mass_quadrotor.unwrap_or(p.m_q);
        p.m_l = o.mass_load.unwrap_or(p.m_l);
        p.inertia = o.inertia.unwrap_or(p.inertia);
        p.i_p = o.pulley_inertia.unwrap_or(p.i_p);
        p.r = o.pulley_radius.unwrap_or(p.r);
        p
    }

    /// Reference input `u_des`.
    pub fn u_des(&self) -> Input {
        let p = self.params();
        match &self.spec.mpc.u_des {
            UDesSpec::Named(UDesName::Hover) => p.hover_input(),
            UDesSpec::Named(UDesName::Paper) => p.paper_u_des(),
            UDesSpec::Values(v) => *v,
        }
    }

    /// The resolved world as TOML.
    pub fn resolved_toml(&self) -> String {
        toml::to_string(&self.spec).expect("a world serializes")
    }
}

/// A TOML or schema error as a [`WorldError`] with its line, column and field.
pub fn parse_error(text: &str, file: &str, e: &toml::de::Error) -> WorldError {
    let (line, column) = e.span().map_or((None, None), |s| {
        let (l, c) = line_col(text, s.start);
        (Some(l), Some(c))
    });
    let field = e
        .span()
        .and_then(|s| path_at(text, s.start))
        .or_else(|| backticked(e.message()))
        .unwrap_or_else(|| "<file>".into());
    WorldError {
        file: file.into(),
        line,
        column,
        field,
        message: user_message(e.message()),
    }
}

/// A serde message in the user's words: no Rust type names.
pub fn user_message(m: &str) -> String {
    if m.contains("UDesSpec") {
        return "must be \"hover\", \"paper\" or five numbers [f, M_x, M_y, M_z, tau]".into();
    }
    if m.contains("untagged enum") {
        return "has a value of a form this field does not take".into();
    }
    // serde names Rust types; say what a person would write
    let mut out = m.to_string();
    for (rust, words) in [
        ("expected f64", "expected a number"),
        ("expected usize", "expected a whole number, 0 or more"),
        ("expected u64", "expected a whole number, 0 or more"),
        ("expected u32", "expected a whole number, 0 or more"),
        ("expected i64", "expected a whole number"),
        ("expected a sequence", "expected an array"),
        ("floating point", "number"),
        ("invalid type: map", "invalid type: a table"),
        ("invalid type: sequence", "invalid type: an array"),
    ] {
        out = out.replace(rust, words);
    }
    out
}

type Invalid = (String, String);

fn positive(field: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((field.into(), format!("must be a positive number, got {v}")))
    }
}

fn finite(field: &str, v: &[f64]) -> Result<(), Invalid> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(x) => Err((field.into(), format!("must be finite, got {x}"))),
        None => Ok(()),
    }
}

fn range(field: &str, r: [f64; 2]) -> Result<(), Invalid> {
    finite(field, &r)?;
    if r[1] > r[0] {
        Ok(())
    } else {
        Err((
            field.into(),
            format!("must be [lo, hi] with hi > lo, got {r:?}"),
        ))
    }
}

fn validate(w: &WorldFile) -> Result<(), Invalid> {
    if w.name.trim().is_empty() {
        return Err(("name".into(), "must not be empty".into()));
    }
    if w.name.starts_with('.')
        || !w
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err((
            "name".into(),
            "must be a plain file name: letters, digits, '-', '_' and '.', not starting with '.' (it names the output folder)".into(),
        ));
    }
    let v = &w.vehicle;
    positive("vehicle.mass_quadrotor", v.mass_quadrotor)?;
    positive("vehicle.mass_load", v.mass_load)?;
    for (i, x) in v.inertia.iter().enumerate() {
        positive(&format!("vehicle.inertia[{i}]"), *x)?;
    }
    positive("vehicle.pulley_inertia", v.pulley_inertia)?;
    positive("vehicle.pulley_radius", v.pulley_radius)?;
    positive("vehicle.gravity", v.gravity)?;
    for (i, x) in v.body_size.iter().enumerate() {
        positive(&format!("vehicle.body_size[{i}]"), *x)?;
    }
    positive("vehicle.load_radius", v.load_radius)?;

    let c = &w.cable;
    finite("cable.length_min", &[c.length_min])?;
    if c.length_min < 0.0 {
        return Err((
            "cable.length_min".into(),
            format!("must be >= 0, got {}", c.length_min),
        ));
    }
    positive("cable.length_max", c.length_max)?;
    if c.length_max <= c.length_min {
        return Err((
            "cable.length_max".into(),
            format!(
                "must exceed cable.length_min ({} <= {})",
                c.length_max, c.length_min
            ),
        ));
    }

    let m = &w.mpc;
    if m.horizon == 0 {
        return Err(("mpc.horizon".into(), "must be at least 1".into()));
    }
    if m.horizon > limits::MAX_HORIZON {
        return Err((
            "mpc.horizon".into(),
            format!(
                "{} intervals is beyond what this tool plans (at most {})",
                m.horizon,
                limits::MAX_HORIZON
            ),
        ));
    }
    positive("mpc.dt", m.dt)?;
    if let UDesSpec::Values(u) = &m.u_des {
        finite("mpc.u_des", u)?;
    }
    if m.stage_weights.len() != NX + NU {
        return Err((
            "mpc.stage_weights".into(),
            format!(
                "needs {} entries (20 states, then 5 inputs), got {}",
                NX + NU,
                m.stage_weights.len()
            ),
        ));
    }
    if m.terminal_weights.len() != NX {
        return Err((
            "mpc.terminal_weights".into(),
            format!("needs {NX} entries, got {}", m.terminal_weights.len()),
        ));
    }
    for (f, ws) in [
        ("mpc.stage_weights", &m.stage_weights),
        ("mpc.terminal_weights", &m.terminal_weights),
    ] {
        finite(f, ws)?;
        if let Some(x) = ws.iter().find(|x| **x < 0.0) {
            return Err((f.into(), format!("weights must be >= 0, got {x}")));
        }
    }
    finite("mpc.obstacle_weight", &[m.obstacle_weight])?;
    if m.obstacle_weight < 0.0 {
        return Err(("mpc.obstacle_weight".into(), "must be >= 0".into()));
    }
    if m.cable_points < 2 {
        return Err((
            "mpc.cable_points".into(),
            "must be at least 2 (load and quadrotor)".into(),
        ));
    }
    if m.cable_points > limits::MAX_CABLE_POINTS {
        return Err((
            "mpc.cable_points".into(),
            format!(
                "{} is more than this tool evaluates (at most {}; the paper uses 11)",
                m.cable_points,
                limits::MAX_CABLE_POINTS
            ),
        ));
    }
    finite("mpc.alpha", &[m.alpha])?;
    if m.alpha < 2.0 {
        return Err((
            "mpc.alpha".into(),
            format!("must be >= 2 so that eq. 13 is smooth, got {}", m.alpha),
        ));
    }
    positive("mpc.beta", m.beta)?;
    finite("mpc.safety_margin", &[m.safety_margin])?;
    if m.safety_margin < 0.0 || m.safety_margin > 1.0 {
        return Err((
            "mpc.safety_margin".into(),
            format!("must be in [0, 1] m, got {}", m.safety_margin),
        ));
    }
    if m.constraint_samples > 16 {
        return Err((
            "mpc.constraint_samples".into(),
            format!(
                "at most 16 samples between two nodes, got {}",
                m.constraint_samples
            ),
        ));
    }
    positive("mpc.activation_distance", m.activation_distance)?;
    positive("mpc.constraint_penalty", m.constraint_penalty)?;
    if let Some(t) = m.bounds.tilt_rad
        && !(t > 0.0 && t < std::f64::consts::FRAC_PI_2)
    {
        return Err((
            "mpc.bounds.tilt_rad".into(),
            format!("must be in (0, pi/2), got {t}"),
        ));
    }
    if let Some(r) = m.bounds.body_rate_radps {
        positive("mpc.bounds.body_rate_radps", r)?;
    }
    positive("mpc.gamma", m.gamma)?;
    let b = &m.bounds;
    for (f, r) in [
        ("mpc.bounds.thrust", b.thrust),
        ("mpc.bounds.moment_x", b.moment_x),
        ("mpc.bounds.moment_y", b.moment_y),
        ("mpc.bounds.moment_z", b.moment_z),
        ("mpc.bounds.pulley_torque", b.pulley_torque),
    ] {
        if let Some(r) = r {
            range(f, r)?;
        }
    }
    if m.converged.max_iterations == 0 {
        return Err((
            "mpc.converged.max_iterations".into(),
            "must be at least 1".into(),
        ));
    }
    positive("mpc.converged.tolerance", m.converged.tolerance)?;

    for (name, s) in [("initial", &w.initial), ("goal", &w.goal)] {
        let x = s.state();
        finite(name, &x)?;
        let pn = (s.cable_direction.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if (pn - 1.0).abs() > 1e-6 {
            return Err((
                format!("{name}.cable_direction"),
                format!("must be a unit vector, its norm is {pn}"),
            ));
        }
        let pw: f64 = (0..3)
            .map(|i| s.cable_direction[i] * s.cable_angular_velocity[i])
            .sum();
        if pw.abs() > 1e-6 {
            return Err((
                format!("{name}.cable_angular_velocity"),
                format!("must be perpendicular to the cable (p . omega = {pw})"),
            ));
        }
        if s.cable_direction[2] >= 0.0 {
            return Err((
                format!("{name}.cable_direction"),
                format!(
                    "must point down from the quadrotor to the load (a negative z), got {:?}: a cable holds a load below it",
                    s.cable_direction
                ),
            ));
        }
        if s.attitude[1].cos().abs() < 1e-3 {
            return Err((
                format!("{name}.attitude"),
                "pitch at +-90 degrees is an Euler-angle singularity".into(),
            ));
        }
        if s.cable_length < c.length_min || s.cable_length > c.length_max {
            return Err((
                format!("{name}.cable_length"),
                format!(
                    "{} is outside [cable.length_min, cable.length_max] = [{}, {}]",
                    s.cable_length, c.length_min, c.length_max
                ),
            ));
        }
        if s.cable_length < model::MIN_CABLE_LENGTH {
            return Err((
                format!("{name}.cable_length"),
                "must be positive (eq. 4 divides by it)".into(),
            ));
        }
    }

    let s = &w.simulation;
    positive("simulation.t_final", s.t_final)?;
    positive("simulation.step", s.step)?;
    if s.t_final < m.dt * (1.0 - 1e-9) {
        return Err((
            "simulation.t_final".into(),
            format!(
                "{} s is shorter than one control interval (mpc.dt = {} s): the run would take no step",
                s.t_final, m.dt
            ),
        ));
    }
    let control_steps = (s.t_final / m.dt).round();
    let physics_steps = (s.t_final / s.step).round();
    if control_steps > limits::MAX_CONTROL_STEPS as f64 {
        return Err((
            "simulation.t_final".into(),
            format!(
                "{} s is {control_steps:.0} control steps of {} s, more than this tool runs (at most {})",
                s.t_final,
                m.dt,
                limits::MAX_CONTROL_STEPS
            ),
        ));
    }
    if physics_steps > limits::MAX_PHYSICS_STEPS as f64 {
        return Err((
            "simulation.t_final".into(),
            format!(
                "{} s is {physics_steps:.0} physics steps of {} s, more than this tool runs (at most {})",
                s.t_final,
                s.step,
                limits::MAX_PHYSICS_STEPS
            ),
        ));
    }
    let work = control_steps * m.horizon as f64 * (1.0 + m.cable_points as f64 / 20.0);
    if work > limits::MAX_WORK {
        return Err((
            "mpc.horizon".into(),
            format!(
                "{control_steps:.0} control steps x {} intervals x {} cable points is more work than this tool takes on for one run (shorten simulation.t_final or the horizon)",
                m.horizon, m.cable_points
            ),
        ));
    }
    if s.step > m.dt {
        return Err((
            "simulation.step".into(),
            format!("must not exceed mpc.dt ({} > {})", s.step, m.dt),
        ));
    }
    let ratio = m.dt / s.step;
    if (ratio - ratio.round()).abs() > 1e-9 * ratio {
        return Err((
            "simulation.step".into(),
            format!(
                "mpc.dt ({}) must be a whole multiple of it ({})",
                m.dt, s.step
            ),
        ));
    }

    let g = &w.gate;
    finite("gate.min_clearance_m", &[g.min_clearance_m])?;
    positive("gate.goal_tolerance_m", g.goal_tolerance_m)?;
    if let Some(ms) = g.max_step_ms {
        positive("gate.max_step_ms", ms)?;
    }
    finite("cable.radius", &[c.radius])?;
    if c.radius < 0.0 {
        return Err(("cable.radius".into(), "must be >= 0".into()));
    }

    let pv = &w.plant_vehicle;
    for (f, v) in [
        ("plant_vehicle.mass_quadrotor", pv.mass_quadrotor),
        ("plant_vehicle.mass_load", pv.mass_load),
        ("plant_vehicle.pulley_inertia", pv.pulley_inertia),
        ("plant_vehicle.pulley_radius", pv.pulley_radius),
    ] {
        if let Some(v) = v {
            positive(f, v)?;
        }
    }
    if let Some(i) = pv.inertia {
        for (k, v) in i.iter().enumerate() {
            positive(&format!("plant_vehicle.inertia[{k}]"), *v)?;
        }
    }
    finite("plant_vehicle.attachment_offset", &pv.attachment_offset)?;
    if s.plant == PlantKind::Model && pv.attachment_offset != [0.0; 3] {
        return Err(("plant_vehicle.attachment_offset".into(), "needs simulation.plant = \"rapier\" (the analytic model attaches the cable at the centre of mass)".into()));
    }

    let d = &w.disturbances;
    finite("disturbances.wind_force_n", &d.wind_force_n)?;
    finite("disturbances.gust_std_n", &[d.gust_std_n])?;
    if d.gust_std_n < 0.0 {
        return Err(("disturbances.gust_std_n".into(), "must be >= 0".into()));
    }
    if d.gust_std_n > 0.0 {
        positive("disturbances.gust_time_constant_s", d.gust_time_constant_s)?;
    }
    for (i, p) in d.pushes.iter().enumerate() {
        finite(&format!("disturbances.pushes[{i}].t_s"), &[p.t_s])?;
        positive(
            &format!("disturbances.pushes[{i}].duration_s"),
            p.duration_s,
        )?;
        finite(&format!("disturbances.pushes[{i}].force_n"), &p.force_n)?;
    }
    if s.plant == PlantKind::Model && d.any() {
        return Err(("disturbances".into(), "external forces need simulation.plant = \"rapier\" (the analytic model has no force inputs)".into()));
    }
    let se = &w.sensor;
    if se.delay_steps as f64 > physics_steps {
        return Err((
            "sensor.delay_steps".into(),
            format!(
                "{} physics steps is longer than the run ({physics_steps:.0} steps): the planner would never see a measurement",
                se.delay_steps
            ),
        ));
    }
    for (f, v) in [
        ("sensor.position_std_m", se.position_std_m),
        ("sensor.direction_std", se.direction_std),
        ("sensor.attitude_std_rad", se.attitude_std_rad),
        ("sensor.velocity_std_mps", se.velocity_std_mps),
        ("sensor.rate_std_radps", se.rate_std_radps),
        ("sensor.length_std_m", se.length_std_m),
        ("sensor.length_rate_std_mps", se.length_rate_std_mps),
    ] {
        finite(f, &[v])?;
        if v < 0.0 {
            return Err((f.into(), format!("must be >= 0, got {v}")));
        }
    }
    if s.plant == PlantKind::Rapier {
        let st = &w.initial;
        for (f, v) in [
            ("initial.load_velocity", st.load_velocity),
            ("initial.cable_angular_velocity", st.cable_angular_velocity),
            ("initial.body_rates", st.body_rates),
        ] {
            if v != [0.0; 3] {
                return Err((f.into(), "the rapier plant starts at rest: give zero velocities (or use simulation.plant = \"model\")".into()));
            }
        }
        if st.cable_length_rate != 0.0 {
            return Err((
                "initial.cable_length_rate".into(),
                "the rapier plant starts at rest".into(),
            ));
        }
    }
    Ok(())
}

fn resolve_plates(w: &WorldFile) -> Result<Vec<Plate>, Invalid> {
    let mut names = std::collections::HashSet::new();
    w.obstacles
        .plates
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let f = |k: &str| format!("obstacles.plates[{i}].{k}");
            if p.name.trim().is_empty() {
                return Err((f("name"), "must not be empty".into()));
            }
            if !names.insert(p.name.clone()) {
                return Err((f("name"), format!("`{}` names another plate too", p.name)));
            }
            finite(&f("at"), &[p.at])?;
            finite(&f("velocity"), &p.velocity)?;
            positive(&f("thickness"), p.thickness)?;
            let given = [p.x, p.y, p.z];
            let axis = ["x", "y", "z"];
            let n = p.normal.index();
            if given[n].is_some() {
                return Err((
                    f(axis[n]),
                    format!(
                        "a plate with normal `{}` has no range along its normal; give `at` instead",
                        axis[n]
                    ),
                ));
            }
            let [a, b] = p.normal.in_plane();
            let mut span = [[0.0; 2]; 2];
            for (j, ax) in [a, b].into_iter().enumerate() {
                let r = given[ax].ok_or_else(|| {
                    (
                        f(axis[ax]),
                        format!(
                            "a plate with normal `{}` needs its range along {}",
                            axis[n], axis[ax]
                        ),
                    )
                })?;
                range(&f(axis[ax]), r)?;
                span[j] = r;
            }
            Ok(Plate {
                name: p.name.clone(),
                normal: p.normal,
                at: p.at,
                span,
                thickness: p.thickness,
                velocity: p.velocity,
            })
        })
        .collect()
}

/// The start and the goal must keep every body clear of every plate: the cable points (the
/// paper's view), and the true shapes of the audit (the quadrotor's box at its attitude, the
/// cable's capsule, the load's ball), the start against the plates at t = 0, the goal against
/// them at `t_final`.
fn check_start_clear(w: &World) -> Result<(), Invalid> {
    use parry3d_f64::math::{Pose, Vector};
    use parry3d_f64::query;
    use parry3d_f64::shape::{Ball, Capsule, Cuboid};
    let v = |a: [f64; 3]| Vector::new(a[0], a[1], a[2]);
    let vs = &w.spec.vehicle;
    let body = Cuboid::new(v(vs.body_size.map(|x| 0.5 * x)));
    let ball = Ball::new(vs.load_radius);
    for (name, st, t) in [
        ("initial", &w.spec.initial, 0.0),
        ("goal", &w.spec.goal, w.spec.simulation.t_final),
    ] {
        let x = st.state();
        let n = w.spec.mpc.cable_points;
        let q = model::quadrotor_position(&x);
        let load = [x[0], x[1], x[2]];
        let r = model::rotation(&[x[idx::PHI], x[idx::PHI + 1], x[idx::PHI + 2]]);
        let rot = rapier3d_f64::glamx::DMat3::from_cols(
            v([r[0][0], r[1][0], r[2][0]]),
            v([r[0][1], r[1][1], r[2][1]]),
            v([r[0][2], r[1][2], r[2][2]]),
        );
        let quad_pose = Pose::from_parts(
            v(q),
            rapier3d_f64::glamx::DQuat::from_mat3(&rot).normalize(),
        );
        let cable = Capsule::new(v(q), v(load), w.spec.cable.radius);
        for (i, plate) in w.plates.iter().enumerate() {
            for k in 0..n {
                let s = k as f64 / (n - 1) as f64;
                let pt: [f64; 3] = std::array::from_fn(|j| x[j] - s * x[idx::L] * x[idx::P + j]);
                if plate.in_footprint(&pt, t)
                    && plate.normal_offset(&pt, t).abs() <= 0.5 * plate.thickness
                {
                    return Err((
                        format!("obstacles.plates[{i}]"),
                        format!(
                            "the {name} state puts cable point {k} at {pt:?} inside plate `{}`",
                            plate.name
                        ),
                    ));
                }
            }
            let pp = Pose::from_translation(v(plate.center(t)));
            let shape = Cuboid::new(v(plate.half_extents()));
            let d = |r: Result<query::ShapeDistance, _>| r.map_or(f64::INFINITY, |s| s.distance);
            let dists = [
                (
                    "quadrotor's box",
                    d(query::distance(&quad_pose, &body, &pp, &shape)),
                ),
                (
                    "cable",
                    d(query::distance(&Pose::IDENTITY, &cable, &pp, &shape)),
                ),
                (
                    "load's ball",
                    d(query::distance(
                        &Pose::from_translation(v(load)),
                        &ball,
                        &pp,
                        &shape,
                    )),
                ),
            ];
            if let Some((b, _)) = dists.iter().find(|(_, dist)| *dist <= 0.0) {
                return Err((
                    format!("{name}"),
                    format!(
                        "the {name} state puts the {b} inside or against plate `{}` (obstacles.plates[{i}]{})",
                        plate.name,
                        if t > 0.0 {
                            format!(", where it is at t = {t} s")
                        } else {
                            String::new()
                        }
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The first backticked word of a serde message (`missing field `name``).
fn backticked(msg: &str) -> Option<String> {
    let start = msg.find('`')? + 1;
    let len = msg[start..].find('`')?;
    Some(msg[start..start + len].to_string())
}

/// Dotted path of the innermost key or value that contains a byte offset.
fn path_at(text: &str, offset: usize) -> Option<String> {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &DeValue<'_>, offset: usize, path: &mut String) {
        match v {
            DeValue::Table(t) => {
                for (k, val) in t.iter() {
                    let in_key = k.span().contains(&offset);
                    if in_key
                        || val.span().contains(&offset)
                        || matches!(val.get_ref(), DeValue::Table(_) | DeValue::Array(_))
                            && contains_deep(val.get_ref(), offset)
                    {
                        if !path.is_empty() {
                            path.push('.');
                        }
                        path.push_str(k.get_ref());
                        if !in_key {
                            walk(val.get_ref(), offset, path);
                        }
                        return;
                    }
                }
            }
            DeValue::Array(a) => {
                for (i, val) in a.iter().enumerate() {
                    if val.span().contains(&offset) || contains_deep(val.get_ref(), offset) {
                        path.push_str(&format!("[{i}]"));
                        walk(val.get_ref(), offset, path);
                        return;
                    }
                }
            }
            _ => {}
        }
    }
    fn contains_deep(v: &DeValue<'_>, offset: usize) -> bool {
        match v {
            DeValue::Table(t) => t.iter().any(|(k, val)| {
                k.span().contains(&offset)
                    || val.span().contains(&offset)
                    || contains_deep(val.get_ref(), offset)
            }),
            DeValue::Array(a) => a
                .iter()
                .any(|val| val.span().contains(&offset) || contains_deep(val.get_ref(), offset)),
            _ => false,
        }
    }
    let doc = DeTable::parse(text).ok()?;
    let root = DeValue::Table(doc.into_inner());
    let mut path = String::new();
    walk(&root, offset, &mut path);
    (!path.is_empty()).then_some(path)
}

/// Line and column of a dotted field path, or of its nearest ancestor present in the file.
fn locate(text: &str, field: &str) -> Option<(usize, usize)> {
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(text).ok()?;
    let mut segs: Vec<Seg> = Vec::new();
    for part in field.split('.') {
        let (name, rest) = part.split_once('[').map_or((part, ""), |(n, r)| (n, r));
        segs.push(Seg::Key(name.to_string()));
        for idx in rest.split('[') {
            if let Ok(i) = idx.trim_end_matches(']').parse::<usize>() {
                segs.push(Seg::Index(i));
            }
        }
    }
    let mut best: Option<usize> = None;
    let mut cur = DeValue::Table(doc.into_inner());
    for seg in segs {
        let next = match (&cur, seg) {
            (DeValue::Table(t), Seg::Key(k)) => t
                .iter()
                .find(|(kk, _)| kk.get_ref() == &k)
                .map(|(kk, v)| (kk.span().start, v.clone())),
            (DeValue::Array(a), Seg::Index(i)) => a.get(i).map(|v| (v.span().start, v.clone())),
            _ => None,
        };
        match next {
            Some((start, v)) => {
                best = Some(start);
                cur = v.into_inner();
            }
            None => break,
        }
    }
    best.map(|o| line_col(text, o))
}

enum Seg {
    Key(String),
    Index(usize),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_world_is_the_paper() {
        let w = World::default_world();
        assert_eq!(w.spec.mpc.horizon, 60);
        assert_eq!(w.plates.len(), 2);
        assert_eq!(
            w.spec.initial.state(),
            model::hanging_state([0.0, 0.0, 1.0], 1.0)
        );
        assert_eq!(
            w.spec.goal.state(),
            model::hanging_state([6.0, 0.0, 1.0], 1.0)
        );
    }

    #[test]
    fn unknown_field_names_line_and_field() {
        let text = "name = \"t\"\n[mpc]\nhorizon = 10\nhorizn = 3\n";
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!(e.line, Some(4), "{e}");
        assert!(e.field.contains("horizn"), "{e}");
        assert!(e.to_string().starts_with("t.toml:4:"), "{e}");
    }

    #[test]
    fn wrong_type_names_field() {
        let text = "name = \"t\"\n[vehicle]\nmass_load = \"heavy\"\n";
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!(e.line, Some(3), "{e}");
        assert_eq!(e.field, "vehicle.mass_load", "{e}");
    }

    #[test]
    fn semantic_errors_are_located() {
        let cases = [
            (
                "name = \"t\"\n[vehicle]\nmass_load = -0.1\n",
                "vehicle.mass_load",
                3,
            ),
            (
                "name = \"t\"\n[cable]\nlength_min = 0.5\nlength_max = 0.2\n",
                "cable.length_max",
                4,
            ),
            ("name = \"t\"\n[mpc]\nhorizon = 0\n", "mpc.horizon", 3),
            ("name = \"t\"\n[mpc]\ndt = -0.04\n", "mpc.dt", 3),
            (
                "name = \"t\"\n[[obstacles.plates]]\nname = \"a\"\nnormal = \"z\"\nat = 1.0\nx = [1.0, 1.0]\ny = [0.0, 1.0]\n",
                "obstacles.plates[0].x",
                6,
            ),
        ];
        for (text, field, line) in cases {
            let e = World::from_str(text, "t.toml").unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert_eq!(e.line, Some(line), "{e}");
        }
    }

    #[test]
    fn start_inside_obstacle_is_rejected() {
        let text = "name = \"t\"\n[[obstacles.plates]]\nname = \"a\"\nnormal = \"z\"\nat = 1.5\nx = [-1.0, 1.0]\ny = [-1.0, 1.0]\n";
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!(e.field, "obstacles.plates[0]", "{e}");
        assert_eq!(e.line, Some(2), "{e}");
    }

    #[test]
    fn resolved_world_round_trips() {
        let w = World::default_world();
        let again = World::from_str(&w.resolved_toml(), "resolved").unwrap();
        assert_eq!(again.spec, w.spec);
    }
}
