//! The physics plant: rapier simulates the quadrotor, the winch and the load as a multibody that
//! the planner never sees.
//!
//! The chain (reduced coordinates, after `engine-notes.md`): quadrotor (free root) -> spherical
//! joint at the cable attachment point -> a light link body -> prismatic joint along the link's
//! `-z` (the cable) -> load. The prismatic coordinate is the cable length less its initial value;
//! its armature is the reel's reflected inertia `I_p / r^2`, and its limits are the cable-length
//! bounds. Every step applies, in the inertial frame: the thrust `f R e3` and the torque
//! `R (M - tau e_p)` (body moments less the pulley's reaction) on the quadrotor, the winch force
//! pair `+-(tau / r) p` on the load and the link, and the disturbances. Multibody damping is set
//! to zero (rapier's default 0.1 per dof dissipates the swing). The bodies carry no colliders:
//! contacts do not push back; the clearance audit measures the true geometry with parry instead.
//!
//! **What the planner does not know** (`[plant_vehicle]`, each ideal by default, and the ideal
//! path applies the command as before, bit for bit): the rotors, mixer and motors of
//! [`super::rotors`] between the command and the wrench on the body; air drag ([`super::air`]) on
//! the quadrotor and the load; and `cable = "rope"`, a cable that pulls but does not push:
//! quadrotor and load are then two free bodies joined by rapier's rope joint (an impulse joint,
//! distance at most the cable length) from the attachment point to the load, and the reel is
//! the project's own: `(I_p / r^2) L'' = T + tau / r` integrated with the tension of the step
//! before (stable while `I_p / r^2` outweighs the load; validation asks it), stopped at the
//! cable-length bounds, its length the rope's limit. While the rope pulls the load by no more than
//! rounding ([`SLACK_TENSION_N`]) the cable is slack: the tension is 0, and the plant logs the interval (start, duration, the largest
//! gap below the cable length) and the peak tension of the re-tension after it.
//!
//! The cable tension is the force the cable exerts on the load, from the load's acceleration over
//! the step: `T = -p . (m_L (a_L + g e3) - F_ext)`; `T <= 0` is a slack cable, where the
//! taut-cable model no longer holds. (The reel's balance `T = (I_p / r^2) L'' - tau / r` would
//! read the cable-length stop's impulse as tension.)

use super::air::Drag;
use super::rotors::Actuators;
use super::{Bodies, ExternalForces, Plant};
use crate::model::{self, Input, ModelError, Params, State, idx};
use crate::world::{CableModel, PlantVehicleSpec, World};
use rapier3d_f64::glamx::{DMat3, DQuat};
use rapier3d_f64::prelude::*;
use serde::Serialize;

/// A rapier plant: the multibody of the model, or the rope cable.
pub struct RapierPlant {
    world: PhysicsWorld,
    quad: RigidBodyHandle,
    load: RigidBodyHandle,
    cable: Cable,
    prm: Params,
    offset: [f64; 3],
    t: f64,
    h: f64,
    tension: f64,
    last: State,
    actuators: Actuators,
    drag_quad: Drag,
    drag_load: Drag,
    slack: SlackLog,
}

/// How the cable is built.
enum Cable {
    /// The multibody chain; the link between its joints.
    Rod { link: RigidBodyHandle },
    /// The rope joint and the reel.
    Rope {
        joint: ImpulseJointHandle,
        /// Reeled-out length (m) and its rate (m/s).
        len: f64,
        len_dot: f64,
        /// The cable-length bounds (m).
        bounds: [f64; 2],
        /// The reel's reflected inertia `I_p / r^2` (kg).
        inertia: f64,
    },
}

/// A rope's tension at or below this is slack (N): the load's acceleration recovers gravity and
/// the external forces to about 1e-13 N when the rope is slack.
pub const SLACK_TENSION_N: f64 = 1e-9;

/// How long after a re-tension its peak tension is looked for (s).
pub const RETENSION_WINDOW_S: f64 = 0.05;

/// One interval of slack rope.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SlackInterval {
    /// Start (s).
    pub start_s: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// The largest distance of the load below the cable length (m).
    pub max_gap_m: f64,
    /// The largest tension within [`RETENSION_WINDOW_S`] of the re-tension (N); `None` when
    /// the run ended slack.
    pub retension_peak_n: Option<f64>,
}

/// The slack intervals of a rope.
#[derive(Default)]
struct SlackLog {
    done: Vec<SlackInterval>,
    open: Option<SlackInterval>,
    /// The interval whose re-tension peak is being measured, and when it ended.
    after: Option<(SlackInterval, f64)>,
}

impl SlackLog {
    fn observe(&mut self, t: f64, h: f64, slack: bool, gap: f64, tension: f64) {
        if let Some((mut e, end)) = self.after.take() {
            if !slack && t - end <= RETENSION_WINDOW_S + 1e-12 {
                let p = e.retension_peak_n.get_or_insert(tension);
                *p = p.max(tension);
                self.after = Some((e, end));
            } else {
                if e.retension_peak_n.is_none() {
                    e.retension_peak_n = Some(0.0);
                }
                self.done.push(e);
            }
        }
        if slack {
            let e = self.open.get_or_insert(SlackInterval {
                start_s: t - h,
                duration_s: 0.0,
                max_gap_m: 0.0,
                retension_peak_n: None,
            });
            e.duration_s = t - e.start_s;
            e.max_gap_m = e.max_gap_m.max(gap);
        } else if let Some(mut e) = self.open.take() {
            e.retension_peak_n = Some(tension);
            self.after = Some((e, t - h));
        }
    }

    fn all(&self) -> Vec<SlackInterval> {
        let mut v = self.done.clone();
        v.extend(self.after.iter().map(|(e, _)| e.clone()));
        v.extend(self.open.clone());
        v
    }
}

fn v(a: [f64; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}
fn a3(v: Vector) -> [f64; 3] {
    [v.x, v.y, v.z]
}
use crate::world::quat_of;

/// Mass of the massless-in-theory link between the two joints (kg).
const LINK_MASS: f64 = 1e-4;
/// Its inertia (kg m^2).
const LINK_INERTIA: f64 = 1e-8;
/// Rotational inertia given to the point-mass load (kg m^2), tiny so it stays a point mass.
const LOAD_INERTIA: f64 = 1e-9;

impl RapierPlant {
    /// A plant at rest in state `x0` (velocities must be zero), with parameters `prm`, the cable
    /// attached at `offset` (body frame), physics step `h` and cable-length bounds `l_bounds`;
    /// ideal otherwise.
    pub fn new(prm: Params, x0: &State, offset: [f64; 3], h: f64, l_bounds: [f64; 2]) -> Self {
        let pv = PlantVehicleSpec {
            attachment_offset: offset,
            ..Default::default()
        };
        Self::with_vehicle(prm, x0, &pv, h, l_bounds)
    }

    /// The plant of a world, at rest in `x0`.
    pub fn of_world(world: &World, x0: &State) -> Self {
        Self::with_vehicle(
            world.plant_params(),
            x0,
            &world.spec.plant_vehicle,
            world.spec.simulation.step,
            [world.spec.cable.length_min, world.spec.cable.length_max],
        )
    }

    /// A plant at rest in `x0` with the rotors, motors, drag and cable of `pv` (its masses and
    /// inertias are taken from `prm`).
    pub fn with_vehicle(
        prm: Params,
        x0: &State,
        pv: &PlantVehicleSpec,
        h: f64,
        l_bounds: [f64; 2],
    ) -> Self {
        let offset = pv.attachment_offset;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -prm.g);
        world.integration_parameters.dt = h;
        world.integration_parameters.num_solver_iterations = 1;
        let phi = [x0[idx::PHI], x0[idx::PHI + 1], x0[idx::PHI + 2]];
        let rot = model::rotation(&phi);
        let q_rot = quat_of(&rot);
        let l0 = x0[idx::L];
        let p = v([x0[idx::P], x0[idx::P + 1], x0[idx::P + 2]]);
        let x_l = v([x0[0], x0[1], x0[2]]);
        let attach = x_l - p * l0;
        let off_world = q_rot * v(offset);
        let x_q = attach - off_world;

        let quad = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(x_q, q_rot))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    prm.m_q,
                    v(prm.inertia),
                ))
                .can_sleep(false),
        );
        // the link's -z points along the cable
        let link_rot = DQuat::from_rotation_arc(-Vector::Z, p);
        let link = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(attach, link_rot))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    LINK_MASS,
                    Vector::splat(LINK_INERTIA),
                ))
                // the model's link is massless: its small numerical mass must not weigh
                .gravity_scale(0.0)
                .can_sleep(false),
        );
        let load = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(x_l, link_rot))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    prm.m_l,
                    Vector::splat(LOAD_INERTIA),
                ))
                .can_sleep(false),
        );
        let hover = prm.hover_input();
        let actuators = Actuators::new(pv, [hover[0], hover[1], hover[2], hover[3]], h);
        let cable = if pv.cable == CableModel::Rope {
            // two free bodies: the link is not needed
            world.remove_body(link);
            let rope = RopeJointBuilder::new(l0)
                .local_anchor1(v(offset))
                .local_anchor2(Vector::ZERO)
                .build();
            let joint = world.insert_impulse_joint(quad, load, rope);
            // the rope at its length exactly: no tolerated stretch (5 mm by default), and the
            // correction of the reel's motion kept as the load's velocity (no unbiased pass)
            let ip = &mut world.integration_parameters;
            ip.normalized_allowed_linear_error = 0.0;
            ip.normalized_max_corrective_velocity = f64::MAX;
            ip.num_internal_stabilization_iterations = 0;
            Cable::Rope {
                joint,
                len: l0,
                len_dot: 0.0,
                bounds: l_bounds,
                inertia: prm.i_p / (prm.r * prm.r),
            }
        } else {
            Self::rod(
                &mut world,
                [quad, link, load],
                &prm,
                offset,
                l0,
                l_bounds,
                [link_rot, q_rot],
            );
            Cable::Rod { link }
        };
        let mut plant = RapierPlant {
            world,
            quad,
            load,
            cable,
            prm,
            offset,
            t: 0.0,
            h,
            tension: 0.0,
            last: *x0,
            actuators,
            drag_quad: Drag {
                linear: pv.drag_quadrotor_linear_ns_per_m,
                quadratic: pv.drag_quadrotor_quadratic_ns2_per_m2,
            },
            drag_load: Drag {
                linear: pv.drag_load_linear_ns_per_m,
                quadratic: pv.drag_load_quadratic_ns2_per_m2,
            },
            slack: SlackLog::default(),
        };
        plant.last = plant.read_state();
        plant.tension = plant.prm.m_l * plant.prm.g;
        plant
    }

    /// The multibody chain quadrotor -> spherical -> link -> prismatic -> load.
    #[allow(clippy::too_many_arguments)]
    fn rod(
        world: &mut PhysicsWorld,
        [quad, link, load]: [RigidBodyHandle; 3],
        prm: &Params,
        offset: [f64; 3],
        l0: f64,
        l_bounds: [f64; 2],
        [link_rot, q_rot]: [DQuat; 2],
    ) {
        // joint frames chosen so that zero joint coordinates reproduce the initial poses
        let spherical = SphericalJointBuilder::new()
            .local_frame1(Pose::from_parts(v(offset), DQuat::IDENTITY))
            .local_frame2(Pose::from_parts(Vector::ZERO, link_rot.inverse() * q_rot));
        world
            .insert_multibody_joint(quad, link, spherical)
            .expect("a chain, not a cycle");
        let prismatic = PrismaticJointBuilder::new(-Vector::Z)
            .local_anchor1(Vector::ZERO)
            .local_anchor2(Vector::new(0.0, 0.0, l0))
            .limits([l_bounds[0] - l0, l_bounds[1] - l0]);
        world
            .insert_multibody_joint(link, load, prismatic)
            .expect("a chain, not a cycle");
        let id = *world
            .multibody_joints
            .rigid_body_link(load)
            .expect("load is in the multibody");
        let mb = world
            .multibody_joints
            .get_multibody_mut(id.multibody)
            .expect("the multibody");
        mb.damping_mut().fill(0.0);
        let dof = mb.link(id.id).expect("load link").assembly_id();
        mb.armature_mut()[dof] = prm.i_p / (prm.r * prm.r);
    }

    /// Linear and angular velocity of a body: a link's from the multibody's generalized
    /// velocities (the rigid bodies' own velocity fields lag one step behind for multibody
    /// links), a free body's its own.
    fn link_velocity(&self, body: RigidBodyHandle) -> (Vector, Vector) {
        if let Cable::Rope { .. } = self.cable {
            let rb = &self.world.bodies[body];
            return (rb.linvel(), rb.angvel());
        }
        let id = self
            .world
            .multibody_joints
            .rigid_body_link(body)
            .expect("a multibody link");
        let mb = self
            .world
            .multibody_joints
            .get_multibody(id.multibody)
            .expect("the multibody");
        let jac = mb.body_jacobian(id.id);
        if jac.ncols() != mb.ndofs() {
            // before the first step the Jacobians are not built yet
            let rb = &self.world.bodies[body];
            return (rb.linvel(), rb.angvel());
        }
        let v6 = jac * mb.generalized_velocity();
        (
            Vector::new(v6[0], v6[1], v6[2]),
            Vector::new(v6[3], v6[4], v6[5]),
        )
    }

    fn read_state(&self) -> State {
        let (q, l) = (&self.world.bodies[self.quad], &self.world.bodies[self.load]);
        let (q_linvel, q_angvel) = self.link_velocity(self.quad);
        let (l_linvel, _) = self.link_velocity(self.load);
        let rot = *q.rotation();
        let m = DMat3::from_quat(rot);
        let r = |i: usize, j: usize| m.col(j)[i];
        let roll = r(2, 1).atan2(r(2, 2));
        let pitch = (-r(2, 0)).clamp(-1.0, 1.0).asin();
        let yaw = r(1, 0).atan2(r(0, 0));
        let w_world = q_angvel;
        let om = rot.inverse() * w_world;
        let off = rot * v(self.offset);
        let attach = q.translation() + off;
        let v_attach = q_linvel + w_world.cross(off);
        let x_l = l.translation();
        let v_l = l_linvel;
        let d = x_l - attach;
        let len = d.length();
        let p = d / len;
        let v_rel = v_l - v_attach;
        let l_dot = p.dot(v_rel);
        let w = p.cross(v_rel) / len;
        let mut x = [0.0; model::NX];
        x[0..3].copy_from_slice(&a3(x_l));
        x[3..6].copy_from_slice(&a3(p));
        x[6..9].copy_from_slice(&[roll, pitch, yaw]);
        x[9..12].copy_from_slice(&a3(v_l));
        x[12..15].copy_from_slice(&a3(w));
        x[15..18].copy_from_slice(&a3(om));
        x[idx::L] = len;
        x[idx::L_DOT] = l_dot;
        x
    }
}

impl Plant for RapierPlant {
    fn engine(&self) -> String {
        let version = crate::provenance::dep_version("rapier3d-f64");
        match self.cable {
            Cable::Rod { .. } => format!(
                "rapier3d-f64 {version} (multibody: free quadrotor, spherical joint, prismatic winch with armature I_p/r^2)"
            ),
            Cable::Rope { .. } => format!(
                "rapier3d-f64 {version} (free quadrotor and load, rope joint, reel I_p/r^2 integrated by the plant)"
            ),
        }
    }
    fn take_saturation(&mut self) -> f64 {
        self.actuators.take_interval()
    }
    fn report(&self) -> serde_json::Value {
        let rope = matches!(self.cable, Cable::Rope { .. });
        if self.actuators.is_ideal() && !rope {
            return serde_json::Value::Null;
        }
        serde_json::json!({
            "saturation": self.actuators.saturation,
            "cable": if rope { "rope" } else { "rod" },
            "slack_intervals": rope.then(|| self.slack.all()),
            "peak_retension_n": rope.then(|| self.slack.all().iter().filter_map(|e| e.retension_peak_n).fold(0.0, f64::max)),
        })
    }
    fn step_size(&self) -> f64 {
        self.h
    }
    fn time(&self) -> f64 {
        self.t
    }
    fn measure(&self) -> State {
        self.last
    }
    fn tension(&self) -> f64 {
        self.tension
    }
    fn bodies(&self) -> Bodies {
        let q = &self.world.bodies[self.quad];
        let m = DMat3::from_quat(*q.rotation());
        let rot: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| m.col(j)[i]));
        let attach = q.translation() + *q.rotation() * v(self.offset);
        Bodies {
            quad_position: a3(q.translation()),
            quad_rotation: rot,
            attach: a3(attach),
            load: a3(self.world.bodies[self.load].translation()),
        }
    }

    fn advance(&mut self, u: &Input, ext: &ExternalForces) -> Result<(), ModelError> {
        if !u
            .iter()
            .chain(ext.quad.iter())
            .chain(ext.load.iter())
            .all(|x| x.is_finite())
        {
            return Err(ModelError::NonFinite);
        }
        let x = self.last;
        let p = v([x[idx::P], x[idx::P + 1], x[idx::P + 2]]);
        let w = self
            .actuators
            .apply(&[u[0], u[1], u[2], u[3]], self.t, self.h);
        let (f, tau) = (w[0], u[4]);
        let winch = p * (tau / self.prm.r);
        // drag at the velocities at the start of the step (the load's is the state's)
        let mut f_quad = v(ext.quad);
        if !self.drag_quad.is_none() {
            f_quad += v(self.drag_quad.force(a3(self.link_velocity(self.quad).0)));
        }
        let mut f_load = ext.load;
        if !self.drag_load.is_none() {
            let d = self
                .drag_load
                .force([x[idx::V_L], x[idx::V_L + 1], x[idx::V_L + 2]]);
            for i in 0..3 {
                f_load[i] += d[i];
            }
        }
        {
            let q = &mut self.world.bodies[self.quad];
            let rot = *q.rotation();
            q.reset_forces(false);
            q.reset_torques(false);
            q.add_force(rot * Vector::Z * f + f_quad, false);
            q.add_torque(rot * Vector::new(w[1] - tau, w[2], w[3]), false);
        }
        match &mut self.cable {
            Cable::Rod { link } => {
                let l = &mut self.world.bodies[*link];
                l.reset_forces(false);
                l.add_force(-winch, false);
                let l = &mut self.world.bodies[self.load];
                l.reset_forces(false);
                l.add_force(winch + v(f_load), false);
            }
            Cable::Rope {
                joint,
                len,
                len_dot,
                bounds,
                inertia,
            } => {
                // the reel, with the rope's tension of the step before; held at its stops
                *len_dot += self.h * (self.tension + tau / self.prm.r) / *inertia;
                *len += self.h * *len_dot;
                if *len >= bounds[1] {
                    *len = bounds[1];
                    *len_dot = len_dot.min(0.0);
                } else if *len <= bounds[0] {
                    *len = bounds[0];
                    *len_dot = len_dot.max(0.0);
                }
                let j = self
                    .world
                    .impulse_joints
                    .get_mut(*joint, false)
                    .expect("the rope");
                j.data.set_limits(JointAxis::LinX, [0.0, *len]);
                let l = &mut self.world.bodies[self.load];
                l.reset_forces(false);
                l.add_force(v(f_load), false);
            }
        }
        self.world.step();
        self.t += self.h;
        let next = self.read_state();
        if !next.iter().all(|v| v.is_finite()) {
            return Err(ModelError::NonFinite);
        }
        if next[idx::PHI + 1].cos().abs() < model::PITCH_SINGULAR_COS {
            return Err(ModelError::PitchSingular);
        }
        // the force the cable exerts on the load, from the load's own acceleration:
        // m_L (a_L + g e3) = -T p + F_ext (independent of the reel, so a reel at its stop
        // does not read as tension)
        let pn = [next[idx::P], next[idx::P + 1], next[idx::P + 2]];
        let mut t = 0.0;
        for i in 0..3 {
            let a = (next[idx::V_L + i] - x[idx::V_L + i]) / self.h
                + if i == 2 { self.prm.g } else { 0.0 };
            t -= pn[i] * (self.prm.m_l * a - f_load[i]);
        }
        if let Cable::Rope { len, .. } = &self.cable {
            // the plant's truth: a rope that pulled less than rounding was slack
            let slack = t <= SLACK_TENSION_N;
            if slack {
                t = 0.0;
            }
            self.slack
                .observe(self.t, self.h, slack, len - next[idx::L], t);
        }
        self.tension = t;
        self.last = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::AnalyticPlant;

    fn hover_plant_at(offset: [f64; 3]) -> (Params, RapierPlant) {
        let prm = Params::paper();
        let x0 = model::hanging_state([0.0, 0.0, 1.0], 1.0);
        let p = RapierPlant::new(prm.clone(), &x0, offset, 1e-3, [0.0, 1.0]);
        (prm, p)
    }

    fn hover_plant() -> (Params, RapierPlant) {
        hover_plant_at([0.0; 3])
    }

    /// Largest change of any state after `steps` physics steps of the hover input.
    fn hover_drift(prm: &Params, p: &mut RapierPlant, steps: usize) -> f64 {
        let x0 = p.measure();
        for _ in 0..steps {
            p.advance(&prm.hover_input(), &ExternalForces::default())
                .unwrap();
        }
        p.measure()
            .iter()
            .zip(&x0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn offset_attachment_hangs_still_below_the_attachment() {
        let (prm, mut p) = hover_plant_at([0.0, 0.0, -0.05]);
        let b = p.bodies();
        assert!((b.quad_position[2] - 2.05).abs() < 1e-12, "{b:?}");
        let drift = hover_drift(&prm, &mut p, 1000);
        assert!(drift < 1e-6, "drift {drift}");
    }

    #[test]
    fn hover_holds_still() {
        let (prm, mut p) = hover_plant();
        let x0 = p.measure();
        assert!(
            (x0[idx::L] - 1.0).abs() < 1e-12 && (x0[idx::P + 2] + 1.0).abs() < 1e-12,
            "{x0:?}"
        );
        let drift = hover_drift(&prm, &mut p, 2000);
        assert!(drift < 1e-6, "drift {drift}");
        assert!(
            (p.tension() - prm.m_l * prm.g).abs() < 1e-3,
            "tension {}",
            p.tension()
        );
    }

    #[test]
    fn agrees_with_the_analytic_model_over_one_control_step() {
        let (prm, mut p) = hover_plant();
        let mut a = AnalyticPlant::new(prm.clone(), p.measure(), 1e-3);
        // an aggressive input: tilt, extra thrust, reel in
        let u = [23.0, 0.02, 0.03, 0.001, -0.06];
        let mut worst: f64 = 0.0;
        for _ in 0..40 {
            p.advance(&u, &ExternalForces::default()).unwrap();
            a.advance(&u, &ExternalForces::default()).unwrap();
            let (xp, xa) = (p.measure(), a.measure());
            worst = worst.max((0..3).map(|i| (xp[i] - xa[i]).powi(2)).sum::<f64>().sqrt());
        }
        assert!(
            worst < 1e-3,
            "load position differs by {worst} m over 40 ms"
        );
        let (xp, xa) = (p.measure(), a.measure());
        assert!(
            (xp[idx::L] - xa[idx::L]).abs() < 1e-4,
            "L {} vs {}",
            xp[idx::L],
            xa[idx::L]
        );
        // rapier's symplectic Euler leads RK4 by about one step of rate: h |Omega| ~ 1.6e-4 rad here
        for i in 6..9 {
            assert!(
                (xp[i] - xa[i]).abs() < 3e-4,
                "attitude {i}: {} vs {}",
                xp[i],
                xa[i]
            );
        }
    }
}

#[cfg(test)]
mod rope_tests {
    use super::*;
    use crate::sim::AnalyticPlant;

    fn rope_plant(bounds: [f64; 2]) -> (Params, RapierPlant) {
        let prm = Params::paper();
        let x0 = model::hanging_state([0.0, 0.0, 1.0], 1.0);
        let pv = PlantVehicleSpec {
            cable: CableModel::Rope,
            ..Default::default()
        };
        let p = RapierPlant::with_vehicle(prm.clone(), &x0, &pv, 1e-3, bounds);
        (prm, p)
    }

    #[test]
    fn a_taut_rope_flies_as_the_analytic_model() {
        let (prm, mut p) = rope_plant([0.0, 2.0]);
        let mut a = AnalyticPlant::new(prm.clone(), p.measure(), 1e-3);
        // the aggressive input of the rod's test, 0.4 s: the reel runs in at up to 0.8 m/s
        let u = [23.0, 0.02, 0.03, 0.001, -0.06];
        let mut worst: f64 = 0.0;
        for k in 0..400 {
            p.advance(&u, &ExternalForces::default()).unwrap();
            a.advance(&u, &ExternalForces::default()).unwrap();
            let (xp, xa) = (p.measure(), a.measure());
            worst = worst.max((0..3).map(|i| (xp[i] - xa[i]).powi(2)).sum::<f64>().sqrt());
            if k >= 10 {
                // the tension the model computes from the reel, the plant from the load, once
                // the reel's one-step lag has settled (it shrinks by m_L r^2 / I_p = 0.3 a step)
                assert!(
                    (p.tension() - a.tension()).abs() < 2e-3 * a.tension(),
                    "step {k}: {} vs {}",
                    p.tension(),
                    a.tension()
                );
            }
        }
        // the reel is one step behind the rope: about L' h of length
        assert!(
            worst < 1.5e-3,
            "load position differs by {worst} m over 0.4 s"
        );
        assert!(p.slack.all().is_empty());
    }

    #[test]
    fn the_rod_and_the_rope_agree_on_an_attachment_5_cm_below_the_centre_of_mass() {
        // two formulations of the same offset physics (reduced coordinates, and free bodies on
        // an impulse joint): the offset's torque on the quadrotor is in both alike
        let prm = Params::paper();
        let x0 = model::hanging_state([0.0, 0.0, 1.0], 1.0);
        let mut pv = PlantVehicleSpec {
            attachment_offset: [0.0, 0.0, -0.05],
            ..Default::default()
        };
        let mut rod = RapierPlant::with_vehicle(prm.clone(), &x0, &pv, 1e-3, [0.0, 2.0]);
        pv.cable = CableModel::Rope;
        let mut rope = RapierPlant::with_vehicle(prm.clone(), &x0, &pv, 1e-3, [0.0, 2.0]);
        let mut u = prm.hover_input();
        u[0] += 1.0;
        u[2] = 0.02;
        for _ in 0..400 {
            rod.advance(&u, &ExternalForces::default()).unwrap();
            rope.advance(&u, &ExternalForces::default()).unwrap();
        }
        let (a, b) = (rod.measure(), rope.measure());
        // the pitch moment has tilted the quadrotor and swung the load
        assert!(
            a[idx::PHI + 1].abs() > 0.05 && a[idx::P].abs() > 1e-3,
            "{a:?}"
        );
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-3, "load {i}: {} vs {}", a[i], b[i]);
            let j = idx::PHI + i;
            assert!(
                (a[j] - b[j]).abs() < 1e-3,
                "attitude {i}: {} vs {}",
                a[j],
                b[j]
            );
        }
    }
}
