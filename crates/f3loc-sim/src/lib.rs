//! # f3loc-sim
//!
//! f3loc's lab, kept out of the SDK an app links: procedural floorplans
//! ([`layout`]), the phone-recording simulator ([`sim`]) and its walks
//! through a venue's levels ([`venue_walk`]), replaying and
//! evaluating recordings through the localizer with the paper's metrics
//! ([`replay`]) and pictures of posteriors and trajectories ([`picture`]).
//! The `f3loc` command (crate `f3loc-cli`) is its user.

#![warn(missing_docs)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod layout;
pub mod picture;
pub mod replay;
pub mod sim;
pub mod venue_walk;
