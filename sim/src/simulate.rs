//! One push-grasp in rigid-body physics (rapier2d, f64, enhanced determinism), top view of a
//! part lying on a table, in three phases:
//!
//! 1. **Push.** Jaw 1 starts just short of the part and moves along d at constant speed; table
//!    friction at the support points resists. The push has settled when, over
//!    [`SimConfig::settle_travel`], the part touches the face, neither turns nor slides along it,
//!    and moves with the jaw.
//! 2. **Squeeze.** Jaw 1 stops. Jaw 2, spanning the same band, closes from beyond the part with
//!    a bounded force and speed until both jaws touch the part and everything is at rest.
//! 3. **Hold.** The table is taken away. Disturbance forces in several in-plane directions and
//!    torques of both signs act on the part in turn; it is held if it never moves or turns
//!    beyond the hold tolerances.
//!
//! Table friction is not a built-in of a 2D engine: [`support_friction`] applies Coulomb
//! friction at every support point, opposing that point's velocity, as forces before each
//! step (smoothed below [`SimConfig::friction_smoothing`] so that explicit friction stays stable).
//!
//! ```
//! use grasp_core::geometry::{Point, Vector};
//! use grasp_core::gripper::{Gripper, JawWidth};
//! use grasp_sim::config::SimConfig;
//! use grasp_sim::simulate::{GraspSetup, simulate};
//! // A 4 x 2 rectangle (R_max 2) pushed square on its long side, through its COM, by a jaw of
//! // width 2.
//! let rect = [Point::new(-2.0, 0.0), Point::new(2.0, 0.0), Point::new(2.0, 2.0), Point::new(-2.0, 2.0)];
//! let gripper = Gripper { jaw_width: JawWidth::Absolute(2.0), ..Gripper::default() };
//! let jaws = gripper.resolve(4.5, 2.0);
//! let setup = GraspSetup::new(Point::new(-1.0, 0.0), Vector::new(0.0, 1.0), Vector::new(1.0, 0.0), &jaws, 2.0);
//! let outcome = simulate(&setup, &rect, Point::new(0.0, 1.0), &SimConfig::default(), None);
//! assert!(outcome.is_success(), "{outcome:?}");
//! ```

use grasp_core::geometry::{Point, Vector};
use grasp_core::gripper::Jaws;
use rapier2d_f64::prelude::*;

use crate::body::{GraspFrame, PartBody};
use crate::config::SimConfig;
use crate::outcome::{FailurePhase, SimOutcome};

/// The gripper in the simulation's units: lengths in R_max (`grasp_core::gripper`: what
/// each number is).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JawSetup {
    /// Width of each jaw face.
    pub width: f64,
    /// Thickness of each jaw behind its face.
    pub depth: f64,
    /// Jaw 1's longest push after first touching the part.
    pub stroke: f64,
    /// Gap between jaw 1's face and the part when it starts, and jaw 2's when it starts.
    pub approach_gap: f64,
    /// Jaw 2's closing force, in units of the force that slides the part on the table.
    pub closing_force: f64,
    /// Coulomb friction coefficient between jaws and part.
    pub mu: f64,
}

impl JawSetup {
    /// The gripper's numbers (part units) for a part of nominal size `r_max`.
    pub fn new(jaws: &Jaws, r_max: f64) -> JawSetup {
        JawSetup {
            width: jaws.width / r_max,
            depth: jaws.depth / r_max,
            stroke: jaws.stroke / r_max,
            approach_gap: jaws.approach_gap / r_max,
            closing_force: jaws.closing_force,
            mu: jaws.mu,
        }
    }
}

/// The grasp, in the frame the simulation runs in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspSetup {
    pub frame: GraspFrame,
    pub jaws: JawSetup,
}

impl GraspSetup {
    /// A grasp at `contact` along `approach` with its jaw toward `jaw_side` (part coordinates,
    /// unit vectors), with the gripper `jaws` (part units), for a part of nominal size `r_max`.
    pub fn new(
        contact: Point,
        approach: Vector,
        jaw_side: Vector,
        jaws: &Jaws,
        r_max: f64,
    ) -> GraspSetup {
        GraspSetup {
            frame: GraspFrame::new(contact, approach, jaw_side, r_max),
            jaws: JawSetup::new(jaws, r_max),
        }
    }
}

/// Which phase a recorded frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Push,
    Squeeze,
    Hold,
}

/// The state after one step, in the grasp frame (R_max units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceFrame {
    pub time: f64,
    pub phase: Phase,
    /// The COM's position and the part's turn since the start, radians.
    pub com: Vector,
    pub angle: f64,
    /// Where each jaw's face is along d (jaw 2 once it exists).
    pub jaw1_face: f64,
    pub jaw2_face: Option<f64>,
}

/// A recorded motion, for pictures.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// The part's outline relative to its COM, in the grasp frame at the start.
    pub outline: Vec<Vector>,
    /// The jaws' width and depth, R_max.
    pub jaw_width: f64,
    pub jaw_depth: f64,
    pub frames: Vec<TraceFrame>,
}

/// Simulate the grasp on the part with outline `vertices` and centre of mass `com` (part
/// coordinates), recording the motion into `trace` if given.
pub fn simulate(
    setup: &GraspSetup,
    vertices: &[Point],
    com: Point,
    config: &SimConfig,
    trace: Option<&mut Trace>,
) -> SimOutcome {
    let Ok(body) = PartBody::new(&setup.frame, vertices, com, config.support_points) else {
        return SimOutcome {
            failure: Some(FailurePhase::InvalidPart),
            steps: 0,
            push_travel: 0.0,
            push_turn: 0.0,
        };
    };
    let mut scene = Scene::new(setup, body, config, trace);
    let failure = scene.run();
    SimOutcome {
        failure,
        steps: scene.steps,
        push_travel: scene.push_travel,
        push_turn: scene.push_turn,
    }
}

struct Scene<'a> {
    world: PhysicsWorld,
    config: &'a SimConfig,
    setup: &'a GraspSetup,
    body: PartBody,
    part: RigidBodyHandle,
    part_collider: ColliderHandle,
    jaw1: RigidBodyHandle,
    jaw1_collider: ColliderHandle,
    jaw2: Option<(RigidBodyHandle, ColliderHandle)>,
    trace: Option<&'a mut Trace>,
    phase: Phase,
    steps: u64,
    push_travel: f64,
    push_turn: f64,
}

/// Push speed: one R_max per second (the unit of time).
const PUSH_SPEED: f64 = 1.0;

impl<'a> Scene<'a> {
    fn new(
        setup: &'a GraspSetup,
        body: PartBody,
        config: &'a SimConfig,
        trace: Option<&'a mut Trace>,
    ) -> Scene<'a> {
        let mut world = PhysicsWorld {
            gravity: Vector2::ZERO,
            ..PhysicsWorld::default()
        };
        let parameters = &mut world.integration_parameters;
        parameters.dt = config.time_step;
        parameters.num_solver_iterations = config.solver_iterations;
        // Stale contact points would move the contact by up to 5% of R_max between updates.
        parameters.contact_recycling = false;
        let (part, part_collider) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(body.com)
                .additional_mass_properties(MassProperties::new(Vector2::ZERO, 1.0, body.inertia))
                .can_sleep(false),
            ColliderBuilder::new(body.shape.clone())
                .density(0.0)
                .friction(setup.jaws.mu),
        );
        let jaws = &setup.jaws;
        let start = band_extent(&body.outline, jaws.width).map_or(0.0, |(lo, _)| lo);
        let face = start - jaws.approach_gap;
        let (jaw1, jaw1_collider) = world.insert(
            RigidBodyBuilder::kinematic_velocity_based()
                .translation(Vector2::new(jaws.width / 2.0, face - jaws.depth / 2.0))
                .linvel(Vector2::new(0.0, PUSH_SPEED)),
            jaw_collider(setup),
        );
        let mut trace = trace;
        if let Some(t) = trace.as_deref_mut() {
            t.outline = body
                .outline
                .iter()
                .map(|&v| to_vector(v - body.com))
                .collect();
            (t.jaw_width, t.jaw_depth) = (jaws.width, jaws.depth);
            t.frames.clear();
        }
        Scene {
            world,
            config,
            setup,
            body,
            part,
            part_collider,
            jaw1,
            jaw1_collider,
            jaw2: None,
            trace,
            phase: Phase::Push,
            steps: 0,
            push_travel: 0.0,
            push_turn: 0.0,
        }
    }

    fn run(&mut self) -> Option<FailurePhase> {
        if band_extent(&self.body.outline, self.setup.jaws.width).is_none() {
            return Some(FailurePhase::NoContact);
        }
        self.phases().err()
    }

    fn phases(&mut self) -> Result<(), FailurePhase> {
        let pushed = self.push();
        // The part starts at angle 0: its angle now is its turn.
        self.push_turn = self.world.bodies[self.part].rotation().angle();
        pushed?;
        self.squeeze()?;
        self.hold()
    }

    /// Phase 1: push until settled.
    fn push(&mut self) -> Result<(), FailurePhase> {
        let jaws = self.setup.jaws;
        let (lo, hi) =
            band_extent(&self.body.outline, jaws.width).ok_or(FailurePhase::NoContact)?;
        let window = self.config.steps(self.config.settle_travel / PUSH_SPEED);
        let pass_travel = hi - lo + jaws.approach_gap + jaws.depth;
        let mut first_contact: Option<f64> = None;
        let (mut steady, mut apart) = (0, 0);
        loop {
            self.step_with_table();
            self.push_travel += PUSH_SPEED * self.config.time_step;
            let touching = self.touching(self.jaw1_collider);
            match (touching, first_contact) {
                (true, None) => first_contact = Some(self.push_travel),
                (true, Some(_)) => apart = 0,
                (false, Some(_)) => apart += 1,
                (false, None) if self.push_travel > pass_travel => {
                    return Err(FailurePhase::NoContact);
                }
                (false, None) => {}
            }
            if apart > window {
                return Err(FailurePhase::PushEscaped);
            }
            let part = &self.world.bodies[self.part];
            let slip = self.config.settle_slip * PUSH_SPEED;
            let is_steady = touching
                && part.angvel().abs() <= self.config.settle_rotation * PUSH_SPEED
                && part.linvel().x.abs() <= slip
                && (part.linvel().y - PUSH_SPEED).abs() <= slip;
            steady = if is_steady { steady + 1 } else { 0 };
            if steady >= window {
                return Ok(());
            }
            if first_contact.is_some_and(|at| self.push_travel - at > jaws.stroke) {
                return Err(FailurePhase::PushUnsettled);
            }
        }
    }

    /// Phase 2: stop jaw 1, close jaw 2 with the grip force until everything rests.
    fn squeeze(&mut self) -> Result<(), FailurePhase> {
        self.phase = Phase::Squeeze;
        self.world.bodies[self.jaw1].set_linvel(Vector2::ZERO, true);
        let jaws = self.setup.jaws;
        let top = band_top(&self.outline_now(), jaws.width);
        let jaw2 = self.world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector2::new(
                    jaws.width / 2.0,
                    top + jaws.approach_gap + jaws.depth / 2.0,
                ))
                .lock_rotations()
                .enabled_translations(false, true)
                .additional_mass_properties(MassProperties::new(Vector2::ZERO, 1.0, 1.0))
                .can_sleep(false),
            jaw_collider(self.setup).density(0.0),
        );
        self.jaw2 = Some(jaw2);
        let rest_steps = self
            .config
            .steps(self.config.settle_travel / PUSH_SPEED / 3.0);
        let mut touched = false;
        let mut resting = 0;
        for _ in 0..self.config.steps(self.config.max_squeeze_time) {
            self.squeeze_jaw2();
            self.step_with_table();
            let touching2 = self.touching(jaw2.1);
            touched |= touching2;
            if !touched && self.jaw2_face() <= self.jaw1_face() + 1e-3 {
                return Err(FailurePhase::JawTwoMissed);
            }
            let part = &self.world.bodies[self.part];
            let slip = self.config.settle_slip * PUSH_SPEED;
            let at_rest = touching2
                && self.touching(self.jaw1_collider)
                && part.linvel().length() <= slip
                && part.angvel().abs() <= self.config.settle_rotation * PUSH_SPEED
                && self.world.bodies[jaw2.0].linvel().length() <= slip;
            resting = if at_rest { resting + 1 } else { 0 };
            if resting >= rest_steps {
                return Ok(());
            }
        }
        Err(if touched {
            FailurePhase::SqueezeUnsettled
        } else {
            FailurePhase::JawTwoMissed
        })
    }

    /// Phase 3: no table; each disturbance in turn must not move the part out of tolerance.
    fn hold(&mut self) -> Result<(), FailurePhase> {
        self.phase = Phase::Hold;
        let grip = self.grip_force();
        let force =
            (self.config.disturbance * self.setup.jaws.mu).max(self.config.min_disturbance) * grip;
        let torque = force * self.config.disturbance_arm;
        let start = *self.world.bodies[self.part].position();
        let directions = self.config.disturbance_directions;
        let angle_tolerance = self.config.hold_angle_tolerance_deg.to_radians();
        for k in 0..directions + 2 {
            for _ in 0..self.config.steps(self.config.disturbance_time) {
                let part = &mut self.world.bodies[self.part];
                part.reset_forces(true);
                part.reset_torques(true);
                if k < directions {
                    let angle = std::f64::consts::TAU * k as f64 / directions as f64;
                    part.add_force(Vector2::new(angle.cos(), angle.sin()) * force, true);
                } else {
                    part.add_torque(if k == directions { torque } else { -torque }, true);
                }
                self.squeeze_jaw2();
                self.step();
                let now = self.world.bodies[self.part].position();
                let moved = (now.translation - start.translation).length();
                let turned = angle_between(now.rotation.angle(), start.rotation.angle());
                if moved > self.config.hold_position_tolerance || turned > angle_tolerance {
                    return Err(FailurePhase::NotHeld);
                }
            }
        }
        Ok(())
    }

    fn grip_force(&self) -> f64 {
        self.setup.jaws.closing_force * self.config.table_friction
    }

    /// Jaw 2's grip force toward jaw 1, its speed capped.
    fn squeeze_jaw2(&mut self) {
        let Some((jaw2, _)) = self.jaw2 else { return };
        let grip = self.grip_force();
        let jaw = &mut self.world.bodies[jaw2];
        jaw.reset_forces(true);
        jaw.add_force(Vector2::new(0.0, -grip), true);
        if jaw.linvel().y < -self.config.close_speed {
            jaw.set_linvel(Vector2::new(0.0, -self.config.close_speed), true);
        }
    }

    fn step_with_table(&mut self) {
        support_friction(
            &mut self.world.bodies[self.part],
            &self.body,
            self.config.table_friction,
            self.config.friction_smoothing,
        );
        self.step();
    }

    fn step(&mut self) {
        self.world.step();
        self.steps += 1;
        if self.trace.is_none() {
            return;
        }
        let part = &self.world.bodies[self.part];
        let frame = TraceFrame {
            time: self.steps as f64 * self.config.time_step,
            phase: self.phase,
            com: to_vector(part.translation()),
            angle: part.rotation().angle(),
            jaw1_face: self.jaw1_face(),
            jaw2_face: self.jaw2.map(|_| self.jaw2_face()),
        };
        if let Some(trace) = self.trace.as_deref_mut() {
            trace.frames.push(frame);
        }
    }

    fn jaw1_face(&self) -> f64 {
        self.world.bodies[self.jaw1].translation().y + self.setup.jaws.depth / 2.0
    }

    fn jaw2_face(&self) -> f64 {
        self.jaw2.map_or(f64::INFINITY, |(jaw, _)| {
            self.world.bodies[jaw].translation().y - self.setup.jaws.depth / 2.0
        })
    }

    fn touching(&self, jaw: ColliderHandle) -> bool {
        self.world
            .narrow_phase
            .contact_pair(jaw, self.part_collider)
            .is_some_and(|pair| pair.has_any_active_contact())
    }

    /// The outline where the part is now.
    fn outline_now(&self) -> Vec<Vector2> {
        let pose = self.world.bodies[self.part].position();
        self.body
            .outline
            .iter()
            .map(|&v| pose.transform_point(v - self.body.com))
            .collect()
    }
}

type Vector2 = rapier2d_f64::math::Vector;

fn to_vector(v: Vector2) -> Vector {
    Vector::new(v.x, v.y)
}

fn jaw_collider(setup: &GraspSetup) -> ColliderBuilder {
    let jaws = &setup.jaws;
    ColliderBuilder::cuboid(jaws.width / 2.0, jaws.depth / 2.0).friction(jaws.mu)
}

/// Table friction on the part: at each support point, Coulomb friction of its share of the
/// weight opposing its velocity, linear in the speed below `smoothing`. Mass 1, so
/// `deceleration` (mu_table g) is the force per unit load.
pub fn support_friction(part: &mut RigidBody, body: &PartBody, deceleration: f64, smoothing: f64) {
    part.reset_forces(true);
    part.reset_torques(true);
    let pose = *part.position();
    for support in &body.support {
        let point = pose.transform_point(support.offset);
        let velocity = part.velocity_at_point(point);
        let speed = velocity.length().max(smoothing);
        part.add_force_at_point(
            velocity * (-deceleration * support.load / speed),
            point,
            true,
        );
    }
}

/// The size of the turn from angle `b` to angle `a`, in [0, pi]: a part that has turned half
/// a revolution during the push is still measured from where it is.
fn angle_between(a: f64, b: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    ((a - b + PI).rem_euclid(TAU) - PI).abs()
}

/// The lowest and highest y of the outline within the band x in [0, w], if it reaches it.
fn band_extent(outline: &[Vector2], width: f64) -> Option<(f64, f64)> {
    let n = outline.len();
    let mut range: Option<(f64, f64)> = None;
    for i in 0..n {
        let (a, b) = (outline[i], outline[(i + 1) % n]);
        let Some((t0, t1)) = clip_to_band(a.x, b.x, width) else {
            continue;
        };
        for t in [t0, t1] {
            let y = a.y + (b.y - a.y) * t;
            range = Some(range.map_or((y, y), |(lo, hi)| (lo.min(y), hi.max(y))));
        }
    }
    range
}

/// The highest y of the outline in the band.
fn band_top(outline: &[Vector2], width: f64) -> f64 {
    band_extent(outline, width).map_or(f64::NEG_INFINITY, |(_, hi)| hi)
}

/// The parameter range of the segment from x = `a` to x = `b` that lies in [0, width].
fn clip_to_band(a: f64, b: f64, width: f64) -> Option<(f64, f64)> {
    if (a - b).abs() < 1e-15 {
        return (0.0..=width).contains(&a).then_some((0.0, 1.0));
    }
    let (ta, tb) = ((0.0 - a) / (b - a), (width - a) / (b - a));
    let (lo, hi) = (ta.min(tb).max(0.0), ta.max(tb).min(1.0));
    (lo <= hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use grasp_core::gripper::{Gripper, JawWidth};

    fn rect(width: f64, height: f64) -> Vec<Point> {
        vec![
            Point::new(-width / 2.0, 0.0),
            Point::new(width / 2.0, 0.0),
            Point::new(width / 2.0, height),
            Point::new(-width / 2.0, height),
        ]
    }

    fn r_max(width: f64, height: f64) -> f64 {
        ((width / 2.0).powi(2) + (height / 2.0).powi(2)).sqrt()
    }

    /// A push straight up (d = +y) with jaw 1 from `left` to `left + jaw` along the bottom edge.
    fn push_up(left: f64, jaw: f64, mu: f64, size: (f64, f64)) -> GraspSetup {
        let r_max = r_max(size.0, size.1);
        let gripper = Gripper {
            jaw_width: JawWidth::Absolute(jaw),
            mu,
            ..Gripper::default()
        };
        GraspSetup::new(
            Point::new(left, 0.0),
            Vector::new(0.0, 1.0),
            Vector::new(1.0, 0.0),
            &gripper.resolve(2.0 * r_max, r_max),
            r_max,
        )
    }

    fn run(setup: &GraspSetup, outline: &[Point], com: Point) -> (SimOutcome, Trace) {
        let mut trace = Trace::default();
        let outcome = simulate(setup, outline, com, &SimConfig::default(), Some(&mut trace));
        (outcome, trace)
    }

    #[test]
    fn a_rectangle_pushed_flat_through_its_com_stays_square_and_is_held() {
        let part = rect(4.0, 2.0);
        let (outcome, trace) = run(
            &push_up(-1.0, 2.0, 0.7, (4.0, 2.0)),
            &part,
            Point::new(0.0, 1.0),
        );
        assert_eq!(outcome.failure, None);
        let pushed = trace.frames.iter().filter(|f| f.phase == Phase::Push);
        assert!(pushed.clone().all(|f| f.angle.abs() < 1e-3));
        // It moved with the jaw, and the hold found it where the squeeze left it.
        let last_push = pushed.clone().next_back().unwrap();
        assert!(last_push.com.y > 1.0 / r_max(4.0, 2.0) + 0.1);
        assert!(trace.frames.iter().any(|f| f.phase == Phase::Hold));
    }

    #[test]
    fn a_long_bar_pushed_far_off_its_com_turns_the_way_the_voting_rule_says() {
        // Contact far to the right of the COM foot (xi >> r mu): both friction-cone edges have
        // counter-clockwise moments about the COM, so the bar turns counter-clockwise; far to
        // the left, clockwise.
        let bar = rect(10.0, 1.0);
        let com = Point::new(0.0, 0.5);
        let turn_after_a_while = |left: f64| {
            let (outcome, trace) = run(&push_up(left, 1.0, 0.7, (10.0, 1.0)), &bar, com);
            assert!(outcome.failure.is_some(), "{outcome:?}");
            let frame = trace.frames.iter().find(|f| f.time > 0.3).unwrap();
            frame.angle
        };
        assert!(turn_after_a_while(3.0) > 0.05);
        assert!(turn_after_a_while(-4.0) < -0.05);
    }

    #[test]
    fn jaws_beside_the_part_fail_for_no_contact_before_any_step() {
        let part = rect(4.0, 2.0);
        let (outcome, _) = run(
            &push_up(2.5, 1.0, 0.7, (4.0, 2.0)),
            &part,
            Point::new(0.0, 1.0),
        );
        assert_eq!(outcome.failure, Some(FailurePhase::NoContact));
        assert_eq!(outcome.steps, 0);
    }

    #[test]
    fn parallel_faces_hold_with_friction_and_slide_out_without() {
        let part = rect(4.0, 2.0);
        let com = Point::new(0.0, 1.0);
        let (held, _) = run(&push_up(-1.0, 2.0, 0.7, (4.0, 2.0)), &part, com);
        assert_eq!(held.failure, None);
        // Frictionless jaws push and squeeze just as well, but a sideways disturbance slides
        // the part out.
        let (slid, trace) = run(&push_up(-1.0, 2.0, 0.0, (4.0, 2.0)), &part, com);
        assert_eq!(slid.failure, Some(FailurePhase::NotHeld));
        assert!(trace.frames.iter().any(|f| f.phase == Phase::Hold));
    }

    #[test]
    fn the_same_grasp_gives_the_same_motion_every_time() {
        let part = rect(4.0, 2.0);
        let setup = push_up(0.3, 1.5, 0.7, (4.0, 2.0));
        let com = Point::new(0.2, 1.1);
        let (a, trace_a) = run(&setup, &part, com);
        let (b, trace_b) = run(&setup, &part, com);
        assert_eq!(a, b);
        assert_eq!(trace_a, trace_b);
    }

    /// A free part on the table: only the support friction acts.
    fn sliding(linvel: Vector2, angvel: f64) -> (PhysicsWorld, RigidBodyHandle, PartBody) {
        let frame = GraspFrame::new(
            Point::origin(),
            Vector::new(0.0, 1.0),
            Vector::new(1.0, 0.0),
            1.0,
        );
        let square = rect(1.0, 1.0);
        let body = PartBody::new(&frame, &square, Point::new(0.0, 0.5), 32).unwrap();
        let mut world = PhysicsWorld {
            gravity: Vector2::ZERO,
            ..PhysicsWorld::default()
        };
        world.integration_parameters.dt = SimConfig::default().time_step;
        let (part, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(body.com)
                .linvel(linvel)
                .angvel(angvel)
                .additional_mass_properties(MassProperties::new(Vector2::ZERO, 1.0, body.inertia))
                .can_sleep(false),
            ColliderBuilder::new(body.shape.clone()).density(0.0),
        );
        (world, part, body)
    }

    #[test]
    fn table_friction_stops_a_sliding_part_where_coulomb_says() {
        // Sliding at v against a deceleration a: it stops after v^2 / (2 a) (give or take a
        // step's travel, explicit integration), straight, without turning.
        let config = SimConfig::default();
        let (v, a, dt) = (1.0, config.table_friction, config.time_step);
        let (mut world, part, body) = sliding(Vector2::new(v, 0.0), 0.0);
        let start = world.bodies[part].translation();
        for _ in 0..100 {
            support_friction(&mut world.bodies[part], &body, a, config.friction_smoothing);
            world.step();
        }
        let part = &world.bodies[part];
        let travelled = (part.translation() - start).x;
        let coulomb = v * v / (2.0 * a);
        assert!(
            (travelled - coulomb).abs() <= v * dt,
            "{travelled} against {coulomb}"
        );
        assert!(part.linvel().length() < 1e-2, "{:?}", part.linvel());
        assert!(part.rotation().angle().abs() < 1e-9);
    }

    #[test]
    fn table_friction_stops_a_spinning_part_and_the_com_stays_put() {
        let config = SimConfig::default();
        let (mut world, part, body) = sliding(Vector2::ZERO, 3.0);
        let start = world.bodies[part].translation();
        for _ in 0..200 {
            support_friction(
                &mut world.bodies[part],
                &body,
                config.table_friction,
                config.friction_smoothing,
            );
            world.step();
        }
        let part = &world.bodies[part];
        assert!(part.angvel().abs() < 1e-2, "{}", part.angvel());
        assert!((part.translation() - start).length() < 1e-6);
    }

    #[test]
    fn turns_are_measured_the_short_way_round() {
        use std::f64::consts::PI;
        assert!((angle_between(PI - 0.01, -PI + 0.01) - 0.02).abs() < 1e-12);
        assert!((angle_between(0.3, -0.2) - 0.5).abs() < 1e-12);
        assert!((angle_between(-0.2, 0.3) - 0.5).abs() < 1e-12);
        assert!(angle_between(1.0, 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_band_is_clipped_exactly() {
        let square = [
            Vector2::new(-1.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 2.0),
            Vector2::new(-1.0, 2.0),
        ];
        assert_eq!(band_extent(&square, 0.5), Some((0.0, 2.0)));
        assert_eq!(band_extent(&square, 2.0), Some((0.0, 2.0)));
        let shifted: Vec<Vector2> = square.iter().map(|v| *v + Vector2::new(3.0, 0.0)).collect();
        assert_eq!(band_extent(&shifted, 1.0), None);
    }
}
