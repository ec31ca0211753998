//! `grasp-sim`: rigid-body physics of push-grasps, the project's independent yardstick for the
//! analytic model (no networking, no wire format).
//!
//! The model (`grasp-core`) proves a grasp successful from geometry and friction cones; this
//! crate asks a physics engine (rapier2d, f64, enhanced determinism) instead: jaw 1 pushes the
//! part across a table, jaw 2 squeezes it, and disturbances test the hold. The two answer the
//! same question for the same grasp on the same perturbed part, so the model's Q can be held
//! against the physics success rate.
//!
//! - [`config`]: every constant of the simulation, with its default and its check.
//! - [`body`]: the part in the grasp frame: convex pieces, mass at the COM, support points.
//! - [`simulate`]: one grasp through the push, squeeze and hold phases.
//! - [`outcome`]: what a simulated grasp ends in, by failure phase.
//! - [`batch`]: many grasps over the planner's perturbation streams, tallied per grasp.
//! - [`plan`]: the best grasp by physics, the certified race on simulated outcomes.
//!
//! Architecture Invariant: a simulated outcome depends only on (part, grasp, gripper,
//! configuration, perturbation index, seed): never on threads, shards or machine.

pub mod batch;
pub mod body;
pub mod config;
pub mod outcome;
pub mod plan;
pub mod simulate;

/// The version of the physics (the rapier2d scene, its constants, the phases): bump it with
/// any change that can change a simulated outcome, so cached simulations of the old physics
/// are not taken for new ones.
pub const PHYSICS_VERSION: u32 = 2;
