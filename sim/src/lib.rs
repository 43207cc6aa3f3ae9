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

pub mod anatomy;
pub mod body;
pub mod bounds;
pub mod controller;
pub mod experiment;
pub mod gait;
pub mod mechanics;
pub mod muscle;
pub mod network;
pub mod neuron;
pub mod npg_sensors;
pub mod params;
pub mod path;
pub mod robustness;
pub mod sim;
pub mod study;

pub use anatomy::{
    BodyPart, Joint, Leg, Link, Muscle, Synergy, JOINTS, LEGS, LINKS, MUSCLES, SYNERGIES,
};
pub use controller::{LegController, Phase};
pub use gait::{Gait, LegSummary, Step, StepFigures};
pub use params::{ParamError, ParamSet};
pub use sim::{Event, FallReason, Input, InputError, Observation, Push, Simulation, Status};
