//! Validation of a parsed world: every field's range, the limits a machine can hold, the plates,
//! and the start and goal clear of every plate on the true shapes.

use super::*;
use crate::model::{self, NU, NX, idx};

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
    /// Largest `mpc.converged.max_iterations` (SQP iterations per control step; default 50).
    pub const MAX_SQP_ITERATIONS: usize = 1_000;
    /// Most plates in one world (each is checked against every body at every physics step).
    pub const MAX_PLATES: usize = 256;
    /// Most pushes in one world.
    pub const MAX_PUSHES: usize = 256;
    /// Most items of `controller.command` (the program and its arguments).
    pub const MAX_COMMAND_ARGS: usize = 256;

    // The ranges where the model and parry's queries are sound (parry's EPA panics on boxes
    // of 1e200 m). Every shipped world lies well inside them.
    /// Positions (the load, every plate, at every time of the run): within +-1e4 m.
    pub const MAX_POSITION_M: f64 = 1e4;
    /// Sizes (the quadrotor's box, the load's ball, a plate's thickness and extents, the pulley
    /// radius): at least 1 mm ...
    pub const MIN_SIZE_M: f64 = 1e-3;
    /// ... and at most 1 km; also the longest cable and the cable's radius.
    pub const MAX_SIZE_M: f64 = 1e3;
    /// Masses: within [1e-3, 1e4] kg.
    pub const MASS_KG: [f64; 2] = [1e-3, 1e4];
    /// Moments of inertia: within [1e-9, 1e6] kg m^2.
    pub const INERTIA_KGM2: [f64; 2] = [1e-9, 1e6];
    /// Velocities and rates: within +-1e3 m/s or rad/s.
    pub const MAX_SPEED: f64 = 1e3;
    /// Euler angles: within +-100 rad.
    pub const MAX_ANGLE_RAD: f64 = 100.0;
    /// Forces (wind, pushes, gusts, input bounds and `u_des`): within +-1e5 N (N m).
    pub const MAX_FORCE_N: f64 = 1e5;
    /// `mpc.dt`: within [1e-3, 10] s.
    pub const DT_S: [f64; 2] = [1e-3, 10.0];
    /// `simulation.step`: within [1e-6, 1] s.
    pub const STEP_S: [f64; 2] = [1e-6, 1.0];
    /// `simulation.t_final` and push times: at most 1e5 s.
    pub const MAX_TIME_S: f64 = 1e5;
    /// Gravity: within (0, 100] m/s^2.
    pub const MAX_GRAVITY: f64 = 100.0;
    /// Sensor noise standard deviations: at most 100 (m, rad, m/s, rad/s).
    pub const MAX_NOISE: f64 = 100.0;
}

type Invalid = (String, String);

/// The unit of lengths in messages.
const M: &str = " m";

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

/// A number in `[lo, hi]`, in `unit`.
fn within(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), Invalid> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err((
            field.into(),
            format!(
                "must be a number in [{}, {}]{unit}, got {}",
                show(lo),
                show(hi),
                show_got(v)
            ),
        ))
    }
}

/// A bound as people write it: `10`, `0.5`, `1e-3`, `1e4`.
fn show(x: f64) -> String {
    if x == 0.0 || (1e-2..=1e3).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// A value as given, short: `1e200` rather than its 201 digits.
fn show_got(x: f64) -> String {
    if !x.is_finite() || x == 0.0 || (1e-4..1e6).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Every entry in `[lo, hi]`, each named by its index.
fn each(field: &str, v: &[f64], lo: f64, hi: f64, unit: &str) -> Result<(), Invalid> {
    for (i, x) in v.iter().enumerate() {
        within(&format!("{field}[{i}]"), *x, lo, hi, unit)?;
    }
    Ok(())
}

fn range(field: &str, r: [f64; 2]) -> Result<(), Invalid> {
    each(field, &r, -limits::MAX_FORCE_N, limits::MAX_FORCE_N, "")?;
    if r[1] > r[0] {
        Ok(())
    } else {
        Err((
            field.into(),
            format!("must be [lo, hi] with hi > lo, got {r:?}"),
        ))
    }
}

pub(super) fn validate(w: &WorldFile) -> Result<(), Invalid> {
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
    use limits::*;
    let (kg, kgm2) = (" kg", " kg m^2");
    let v = &w.vehicle;
    let [m0, m1] = MASS_KG;
    within("vehicle.mass_quadrotor", v.mass_quadrotor, m0, m1, kg)?;
    within("vehicle.mass_load", v.mass_load, m0, m1, kg)?;
    let [i0, i1] = INERTIA_KGM2;
    each("vehicle.inertia", &v.inertia, i0, i1, kgm2)?;
    within("vehicle.pulley_inertia", v.pulley_inertia, i0, i1, kgm2)?;
    within(
        "vehicle.pulley_radius",
        v.pulley_radius,
        MIN_SIZE_M,
        MAX_SIZE_M,
        M,
    )?;
    positive("vehicle.gravity", v.gravity)?;
    within("vehicle.gravity", v.gravity, 0.0, MAX_GRAVITY, " m/s^2")?;
    each("vehicle.body_size", &v.body_size, MIN_SIZE_M, MAX_SIZE_M, M)?;
    within(
        "vehicle.load_radius",
        v.load_radius,
        MIN_SIZE_M,
        MAX_SIZE_M,
        M,
    )?;

    let c = &w.cable;
    finite("cable.length_min", &[c.length_min])?;
    if c.length_min < 0.0 {
        return Err((
            "cable.length_min".into(),
            format!("must be >= 0, got {}", c.length_min),
        ));
    }
    positive("cable.length_max", c.length_max)?;
    within("cable.length_max", c.length_max, 0.0, MAX_SIZE_M, M)?;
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
    within("mpc.dt", m.dt, DT_S[0], DT_S[1], " s")?;
    if let UDesSpec::Values(u) = &m.u_des {
        each("mpc.u_des", u, -MAX_FORCE_N, MAX_FORCE_N, "")?;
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
    within("mpc.alpha", m.alpha, 2.0, 100.0, "")?;
    if m.alpha < 2.0 {
        return Err((
            "mpc.alpha".into(),
            format!("must be >= 2 so that eq. 13 is smooth, got {}", m.alpha),
        ));
    }
    positive("mpc.beta", m.beta)?;
    within("mpc.beta", m.beta, 0.0, MAX_SIZE_M, "")?;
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
    within(
        "mpc.activation_distance",
        m.activation_distance,
        0.0,
        MAX_SIZE_M,
        " m",
    )?;
    positive("mpc.constraint_penalty", m.constraint_penalty)?;
    if let Some(r) = &m.robust {
        if !m.obstacle_method.constraints() {
            return Err((
                "mpc.robust".into(),
                "tightens the constraint rows: it needs mpc.obstacle_method = \"constraints\" or \"both\"".into(),
            ));
        }
        // half the system's weight, as the estimator's cap: beyond it no plan holds anyway
        let cap = 0.5 * (w.vehicle.mass_quadrotor + w.vehicle.mass_load) * w.vehicle.gravity;
        let cap = (cap * 100.0).floor() / 100.0;
        for (f, v) in [
            ("mpc.robust.force_quad_n", r.force_quad_n),
            ("mpc.robust.force_load_n", r.force_load_n),
        ] {
            within(f, v, 0.0, cap, " N (half the system's weight)")?;
        }
        positive("mpc.robust.max_backoff_m", r.max_backoff_m)?;
        within("mpc.robust.max_backoff_m", r.max_backoff_m, 0.0, 1.0, " m")?;
    }
    if let Some(d) = m.attachment_offset {
        for v in d {
            within("mpc.attachment_offset", v, -1.0, 1.0, " m (each component)")?;
        }
    }
    if let Some(tau) = m.motor_time_constant_s {
        within("mpc.motor_time_constant_s", tau, 0.0, limits::DT_S[1], " s")?;
    }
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
        within("mpc.bounds.body_rate_radps", r, 0.0, MAX_SPEED, " rad/s")?;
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
    if m.converged.max_iterations > MAX_SQP_ITERATIONS {
        return Err((
            "mpc.converged.max_iterations".into(),
            format!(
                "{} SQP iterations per control step is beyond what this tool runs (at most {MAX_SQP_ITERATIONS}; the default is 50)",
                m.converged.max_iterations
            ),
        ));
    }
    positive("mpc.converged.tolerance", m.converged.tolerance)?;

    for (name, s) in [("initial", &w.initial), ("goal", &w.goal)] {
        let f = |k: &str| format!("{name}.{k}");
        let (p, sp, a) = (MAX_POSITION_M, MAX_SPEED, MAX_ANGLE_RAD);
        each(&f("load_position"), &s.load_position, -p, p, M)?;
        each(&f("cable_direction"), &s.cable_direction, -1.0, 1.0, "")?;
        each(&f("attitude"), &s.attitude, -a, a, " rad")?;
        each(&f("load_velocity"), &s.load_velocity, -sp, sp, " m/s")?;
        each(
            &f("cable_angular_velocity"),
            &s.cable_angular_velocity,
            -sp,
            sp,
            " rad/s",
        )?;
        each(&f("body_rates"), &s.body_rates, -sp, sp, " rad/s")?;
        within(
            &f("cable_length"),
            s.cable_length,
            -MAX_SIZE_M,
            MAX_SIZE_M,
            M,
        )?;
        within(
            &f("cable_length_rate"),
            s.cable_length_rate,
            -sp,
            sp,
            " m/s",
        )?;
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
    within("simulation.t_final", s.t_final, 0.0, MAX_TIME_S, " s")?;
    within("simulation.step", s.step, STEP_S[0], STEP_S[1], " s")?;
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
                "{} s is {control_steps:.0} control steps of mpc.dt = {} s, more than this tool runs (at most {})",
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
                "{} s is {physics_steps:.0} physics steps of simulation.step = {} s, more than this tool runs (at most {})",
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
                "{control_steps:.0} control steps (simulation.t_final / mpc.dt) x {} intervals x {} cable points (mpc.cable_points) is more work than this tool takes on for one run (shorten simulation.t_final or the horizon)",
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
    within(
        "gate.min_clearance_m",
        g.min_clearance_m,
        -MAX_SIZE_M,
        MAX_SIZE_M,
        M,
    )?;
    positive("gate.goal_tolerance_m", g.goal_tolerance_m)?;
    within(
        "gate.goal_tolerance_m",
        g.goal_tolerance_m,
        0.0,
        MAX_POSITION_M,
        M,
    )?;
    if let Some(ms) = g.max_step_ms {
        positive("gate.max_step_ms", ms)?;
    }
    if let Some(c) = &w.controller {
        if c.command.is_empty() || c.command.len() > limits::MAX_COMMAND_ARGS {
            return Err((
                "controller.command".into(),
                format!(
                    "must be a list of 1 to {} strings, the program first, got {} items",
                    limits::MAX_COMMAND_ARGS,
                    c.command.len()
                ),
            ));
        }
        if let Some(a) = c
            .command
            .iter()
            .find(|a| a.is_empty() || a.len() > 4096 || a.contains('\0'))
        {
            return Err((
                "controller.command".into(),
                format!("each item must be 1 to 4096 characters without NUL, got {a:?}"),
            ));
        }
        within("controller.timeout_s", c.timeout_s, 1e-3, 3600.0, " s")?;
    }
    within("cable.radius", c.radius, 0.0, MAX_SIZE_M, M)?;

    let pv = &w.plant_vehicle;
    for (f, v, [lo, hi], unit) in [
        (
            "plant_vehicle.mass_quadrotor",
            pv.mass_quadrotor,
            MASS_KG,
            kg,
        ),
        ("plant_vehicle.mass_load", pv.mass_load, MASS_KG, kg),
        (
            "plant_vehicle.pulley_inertia",
            pv.pulley_inertia,
            INERTIA_KGM2,
            kgm2,
        ),
        (
            "plant_vehicle.pulley_radius",
            pv.pulley_radius,
            [MIN_SIZE_M, MAX_SIZE_M],
            M,
        ),
    ] {
        if let Some(v) = v {
            within(f, v, lo, hi, unit)?;
        }
    }
    if let Some(i) = pv.inertia {
        each("plant_vehicle.inertia", &i, i0, i1, kgm2)?;
    }
    each(
        "plant_vehicle.attachment_offset",
        &pv.attachment_offset,
        -MAX_SIZE_M,
        MAX_SIZE_M,
        M,
    )?;
    if s.plant == PlantKind::Model && pv.attachment_offset != [0.0; 3] {
        return Err(("plant_vehicle.attachment_offset".into(), "needs simulation.plant = \"rapier\" (the analytic model attaches the cable at the centre of mass)".into()));
    }
    plant_realism(w, pv)?;

    let d = &w.disturbances;
    let n = " N";
    each(
        "disturbances.wind_force_n",
        &d.wind_force_n,
        -MAX_FORCE_N,
        MAX_FORCE_N,
        n,
    )?;
    within("disturbances.gust_std_n", d.gust_std_n, 0.0, MAX_FORCE_N, n)?;
    within(
        "disturbances.gust_time_constant_s",
        d.gust_time_constant_s,
        0.0,
        MAX_TIME_S,
        " s",
    )?;
    if d.gust_std_n > 0.0 && d.gust_time_constant_s <= 0.0 {
        return Err((
            "disturbances.gust_time_constant_s".into(),
            format!(
                "must be positive when disturbances.gust_std_n > 0, got {}",
                d.gust_time_constant_s
            ),
        ));
    }
    if d.pushes.len() > MAX_PUSHES {
        return Err((
            "disturbances.pushes".into(),
            format!(
                "{} pushes is more than this tool takes (at most {MAX_PUSHES})",
                d.pushes.len()
            ),
        ));
    }
    for (i, p) in d.pushes.iter().enumerate() {
        let f = |k: &str| format!("disturbances.pushes[{i}].{k}");
        within(&f("t_s"), p.t_s, -MAX_TIME_S, MAX_TIME_S, " s")?;
        positive(&f("duration_s"), p.duration_s)?;
        within(&f("duration_s"), p.duration_s, 0.0, MAX_TIME_S, " s")?;
        each(&f("force_n"), &p.force_n, -MAX_FORCE_N, MAX_FORCE_N, n)?;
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
        within(f, v, 0.0, MAX_NOISE, "")?;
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

pub(super) fn resolve_plates(w: &WorldFile) -> Result<Vec<Plate>, Invalid> {
    use limits::*;
    if w.obstacles.plates.len() > MAX_PLATES {
        return Err((
            "obstacles.plates".into(),
            format!(
                "{} plates is more than this tool checks (at most {MAX_PLATES})",
                w.obstacles.plates.len()
            ),
        ));
    }
    let t_final = w.simulation.t_final;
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
            let (pos, m) = (MAX_POSITION_M, " m");
            within(&f("at"), p.at, -pos, pos, m)?;
            each(&f("velocity"), &p.velocity, -MAX_SPEED, MAX_SPEED, " m/s")?;
            within(&f("thickness"), p.thickness, MIN_SIZE_M, MAX_SIZE_M, m)?;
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
                each(&f(axis[ax]), &r, -pos, pos, m)?;
                if r[1] - r[0] < MIN_SIZE_M {
                    return Err((
                        f(axis[ax]),
                        format!(
                            "must be [lo, hi] with hi at least {MIN_SIZE_M} m above lo, got {r:?}"
                        ),
                    ));
                }
                span[j] = r;
            }
            // where the plate's motion takes it by the end of the run
            for (k, ax) in axis.iter().enumerate() {
                let lo_hi = if k == n { [p.at; 2] } else { given[k].unwrap_or([0.0; 2]) };
                for e in lo_hi {
                    let there = e + p.velocity[k] * t_final;
                    if there.abs() > pos {
                        return Err((
                            f("velocity"),
                            format!(
                                "moves the plate to {ax} = {there:.4e} m by t_final = {t_final} s, beyond +-{pos:e} m"
                            ),
                        ));
                    }
                }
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
pub(super) fn check_start_clear(w: &World) -> Result<(), Invalid> {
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
        let quad_pose = super::pose_of(q, &r);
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

/// The plant's rotors, motors, drag and cable model: ranges, what needs what, and that each is
/// only asked of the rapier plant.
fn plant_realism(w: &WorldFile, pv: &PlantVehicleSpec) -> Result<(), Invalid> {
    use limits::*;
    let f = |n: &str| format!("plant_vehicle.{n}");
    within(
        &f("motor_time_constant_s"),
        pv.motor_time_constant_s,
        0.0,
        DT_S[1],
        " s",
    )?;
    if let Some(a) = pv.rotor_arm_length_m {
        within(&f("rotor_arm_length_m"), a, MIN_SIZE_M, MAX_SIZE_M, " m")?;
    }
    if let Some(c) = pv.rotor_yaw_moment_per_thrust_m {
        within(&f("rotor_yaw_moment_per_thrust_m"), c, 1e-6, 1.0, " m")?;
    }
    for (n, v) in [
        ("rotor_thrust_min_n", pv.rotor_thrust_min_n),
        ("rotor_thrust_max_n", pv.rotor_thrust_max_n),
    ] {
        if let Some(v) = v {
            within(&f(n), v, -MAX_FORCE_N, MAX_FORCE_N, " N")?;
        }
    }
    if let (Some(lo), Some(hi)) = (pv.rotor_thrust_min_n, pv.rotor_thrust_max_n)
        && lo >= hi
    {
        return Err((
            f("rotor_thrust_max_n"),
            format!("must be above plant_vehicle.rotor_thrust_min_n ({lo} N), got {hi} N"),
        ));
    }
    let rotors = pv.rotor_arm_length_m.is_some();
    for (n, set) in [
        (
            "rotor_yaw_moment_per_thrust_m",
            pv.rotor_yaw_moment_per_thrust_m.is_some(),
        ),
        ("rotor_thrust_min_n", pv.rotor_thrust_min_n.is_some()),
        ("rotor_thrust_max_n", pv.rotor_thrust_max_n.is_some()),
    ] {
        if set && !rotors {
            return Err((
                f(n),
                "needs plant_vehicle.rotor_arm_length_m (the rotors' layout)".into(),
            ));
        }
    }
    if rotors && pv.rotor_yaw_moment_per_thrust_m.is_none() {
        return Err((
            f("rotor_yaw_moment_per_thrust_m"),
            "is needed with plant_vehicle.rotor_arm_length_m (the rotors' yaw moment)".into(),
        ));
    }
    for (n, v) in [
        (
            "drag_quadrotor_linear_ns_per_m",
            pv.drag_quadrotor_linear_ns_per_m,
        ),
        (
            "drag_quadrotor_quadratic_ns2_per_m2",
            pv.drag_quadrotor_quadratic_ns2_per_m2,
        ),
        ("drag_load_linear_ns_per_m", pv.drag_load_linear_ns_per_m),
        (
            "drag_load_quadratic_ns2_per_m2",
            pv.drag_load_quadratic_ns2_per_m2,
        ),
    ] {
        within(&f(n), v, 0.0, MAX_FORCE_N, "")?;
    }
    if pv.cable == CableModel::Rope {
        // the reel is coupled to the rope one step late: stable while it outweighs the load
        let p = w.vehicle.params();
        let i_p = pv.pulley_inertia.unwrap_or(p.i_p);
        let r = pv.pulley_radius.unwrap_or(p.r);
        let m_l = pv.mass_load.unwrap_or(p.m_l);
        if i_p / (r * r) <= m_l {
            return Err((
                f("cable"),
                format!(
                    "\"rope\" needs the reel's inertia over its radius squared (I_p / r^2 = {:.4} kg) above the load's mass ({m_l} kg)",
                    i_p / (r * r)
                ),
            ));
        }
    }
    let ideal = pv.motor_time_constant_s == 0.0
        && !rotors
        && [
            pv.drag_quadrotor_linear_ns_per_m,
            pv.drag_quadrotor_quadratic_ns2_per_m2,
            pv.drag_load_linear_ns_per_m,
            pv.drag_load_quadratic_ns2_per_m2,
        ] == [0.0; 4]
        && pv.cable == CableModel::Rod;
    if !ideal && w.simulation.plant == PlantKind::Model {
        return Err((
            f(if pv.cable == CableModel::Rope {
                "cable"
            } else if rotors {
                "rotor_arm_length_m"
            } else if pv.motor_time_constant_s != 0.0 {
                "motor_time_constant_s"
            } else {
                "drag_quadrotor_linear_ns_per_m"
            }),
            "needs simulation.plant = \"rapier\" (the analytic model is the planner's own: ideal motors, no air, a rigid cable)".into(),
        ));
    }
    Ok(())
}
