//! # felis-sim
//!
//! The neuromechanical model of Felis: the leg controller of Maufroy, Kimura & Takase (2008)
//! (NPG, MOSS, PFCM) driving the two hind legs of an Ekeberg & Pearson (2005) style cat
//! model in rapier2d. Pure and deterministic: no I/O, no threads, no clocks.
//!
//! Entry point: [`Simulation`], built from a [`ParamSet`]; [`Simulation::step`] advances
//! one fixed time step; inputs (`set_psi`, `first_step`, `impulse`, `force`) apply at the
//! next step boundary; [`Simulation::observe`] returns a snapshot.

// Joint- and muscle-indexed numerics read best as index loops.
#![allow(clippy::needless_range_loop)]

pub mod body;
pub mod bounds;
pub mod controller;
pub mod experiment;
pub mod gait;
pub mod mechanics;
pub mod muscle;
pub mod network;
pub mod neuron;
pub mod params;
pub mod robustness;
pub mod sim;
pub mod study;

pub use controller::{LegController, Phase, SYNERGIES};
pub use gait::{Gait, LegSummary, Step, StepFigures};
pub use params::{ParamError, ParamSet};
pub use sim::{Event, FallReason, Input, InputError, Leg, Observation, Push, Simulation, Status};

/// The seven muscles of a leg, in the order used everywhere.
pub const MUSCLES: [&str; 7] = ["IP", "AB", "PB", "VL", "Gas", "TA", "Sol"];
/// The three joints of a leg.
pub const JOINTS: [&str; 3] = ["hip", "knee", "ankle"];

/// Index of a muscle by its name.
pub fn muscle_index(name: &str) -> Option<usize> {
    MUSCLES.iter().position(|m| *m == name)
}
